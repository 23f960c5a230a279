"""``colmap-bridge``: a thin command line over the Python API.

Exit codes: 0 success; 1 the rig report has errors (validate-rig); 2 bad input (the message
names the file and field); 3 batch ran but some frames failed (OUT/manifest.json "failed" says
which, why, and where their logs are); 130 cancelled.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import __version__, atomic
from .calibration.options import LengthUnit, PixelCentre, ReaderOptions, TkaDistortion, TkaScale
from .cancel import CancelToken, Cancelled, cancel_on_sigint
from .errors import BridgeError
from .rig.capture_check import MissingPolicy
from .progress import TqdmProgress
from .validation import size_or_none


def _reader_args(p: argparse.ArgumentParser, *, frames: bool = True) -> None:
    g = p.add_argument_group("calibration reading (defaults: the Tsai reading)")
    g.add_argument("--pixel-centre", choices=[c.value for c in PixelCentre], default=PixelCentre.INTEGER.value,
                   help="pixel convention of the calibration files: 'integer' centres (OpenCV's; COLMAP adds 0.5) "
                        "or 'half' (already COLMAP's)")
    g.add_argument("--tka-distortion", choices=[c.value for c in TkaDistortion], default=TkaDistortion.TSAI.value,
                   help=".tka K/K2: 'tsai' (1/mm^2, 1/mm^4, distorted->undistorted) or 'opencv' (k1, k2)")
    g.add_argument("--tka-scale", choices=[c.value for c in TkaScale], default=TkaScale.SX.value,
                   help=".tka %%S: Tsai's horizontal scale factor sx, or ignored")
    g.add_argument("--krt-unit", choices=[c.value for c in LengthUnit], default=LengthUnit.M.value,
                   help="length unit of *_par.txt K/R/t files (Middlebury's are metres)")
    if frames:
        g.add_argument("--frames", help="comma-separated frame keys to use (default: all)")
    g.add_argument("--missing", choices=[m.value for m in MissingPolicy], default=MissingPolicy.FAIL.value,
                   help="a frame without an image of some camera: 'fail' (default; lists them all), 'skip-frame' "
                        "(leave such frames out) or 'skip-camera' (leave out cameras some frame lacks)")


def _capture_options(args):
    from .rig.capture import CaptureOptions

    reader = ReaderOptions(pixel_centre=PixelCentre(args.pixel_centre), tka_distortion=TkaDistortion(args.tka_distortion),
                           tka_scale=TkaScale(args.tka_scale), krt_unit=LengthUnit(args.krt_unit))
    frames = tuple(f.strip() for f in args.frames.split(",")) if getattr(args, "frames", None) else None
    return CaptureOptions(reader=reader, frames=frames, missing=MissingPolicy(args.missing))


def cmd_validate_rig(args) -> int:
    from .rig import load_capture, validate_rig

    from .rig.capture_check import check_capture, report_findings
    from .rig.volume import box_volume

    capture = load_capture(args.capture, _capture_options(args))
    check = check_capture(capture)
    volume = None
    if args.bbox:
        if not all(a < b for a, b in zip(args.bbox[:3], args.bbox[3:])):
            raise BridgeError(f"expected XMIN YMIN ZMIN XMAX YMAX ZMAX with each min below its max, got {args.bbox}",
                              field="bbox")
        volume = box_volume(args.bbox[:3], args.bbox[3:])
    report = validate_rig(capture.rig, working_radius_mm=args.working_radius, volume=volume)
    report.findings[:0] = report_findings(check, capture)
    print(report.format_text())
    if args.json:
        atomic.write_text(args.json, json.dumps(report.to_dict(), indent=2) + "\n")
    return 0 if report.ok else 1


def cmd_describe_rig(args) -> int:
    from .rig import load_capture, write_rig

    capture = load_capture(args.capture, _capture_options(args))
    out = write_rig(args.output, capture.rig)
    print(f"wrote {out} ({len(capture.rig.cameras)} cameras, {len(capture.rig.pairs)} stereo pairs)")
    return 0


def _progress(args, *, on_pipes: bool = False) -> TqdmProgress:
    """Bars on stderr unless --quiet; into a pipe only where a caller reads them (the add-on runs
    ``reconstruct`` as a child process and follows its bars)."""
    return TqdmProgress(disable=True if args.quiet else (False if on_pipes else None))


def cmd_import_rig(args) -> int:
    from .colmap_model import ImportOptions, SparseOptions, import_rig

    options = ImportOptions(capture=_capture_options(args), sparse=SparseOptions(max_num_features=args.max_features),
                            working_radius_mm=args.working_radius, allow_invalid_rig=args.allow_invalid_rig,
                            depth_range=tuple(args.depth_range) if args.depth_range else None,
                            bbox=tuple(args.bbox) if args.bbox else None).validate()
    token = CancelToken()
    with cancel_on_sigint(token), _progress(args) as progress:
        result = import_rig(args.capture, args.output, options, progress=progress, cancel=token)
    s = result.summary
    for note in result.notes:
        print(f"note: {note}")
    print(f"workspace {result.workspace}: {len(s['frames'])} frame(s), {len(s['cameras'])} cameras, "
          f"{result.num_points3D} sparse points (median reprojection {result.median_reprojection_px:.3f} px)")
    for name, cam in s["cameras"].items():
        print(f"  {name:<8} {cam['model']:<12} max residual vs calibration {cam['max_residual_px']:.2e} px")
    return 0


def cmd_evaluate(args) -> int:
    from .evaluate import EvaluateOptions, evaluate

    options = EvaluateOptions(tolerance_mm=args.tolerance, min_stereo_views=0 if args.all_ground_truth else 2,
                              heatmap_max_mm=args.heatmap_max)
    scores = evaluate(args.input, gt_mesh=args.gt, gt_depth=args.gt_depth, mask=args.mask, options=options,
                      json_path=args.json, heatmap_path=args.heatmap)
    print(scores.format_text())
    return 0


def cmd_patch_match(args) -> int:
    from .mvs.patchmatch import PatchMatchOptions, patch_match

    options = PatchMatchOptions(window_radius=args.window_radius, window_step=args.window_step,
                                num_iterations=args.num_iterations, geom_consistency=not args.no_geom_consistency,
                                max_image_size=size_or_none(args.max_image_size), depth_min=_auto(args.depth_min),
                                depth_max=_auto(args.depth_max),
                                filter_min_num_consistent=args.filter_min_num_consistent).validate()
    token = CancelToken()
    with cancel_on_sigint(token), _progress(args) as progress:
        timings = patch_match(args.workspace, options, backend=args.backend, force=args.force, progress=progress,
                              cancel=token)
    for t in timings:
        print(f"  {t.name:<36} photometric {t.photometric_s:6.1f} s  geometric {t.geometric_s:6.1f} s  "
              f"{t.valid_pixels} valid pixels")
    return 0


def _auto(value: float | None) -> float | None:
    """COLMAP's -1 (any value <= 0) for "from the data" -> None."""
    return None if value is None or value <= 0 else value


def cmd_seed_grow(args) -> int:
    from dataclasses import replace

    from .mvs.seedgrow import SeedGrowOptions, read_parameter_file, seed_grow
    from .mvs.seedgrow.options import parse_assignments

    options = read_parameter_file(args.params) if args.params else SeedGrowOptions()
    options = replace(options, **parse_assignments(args.set or [])).validate()
    token = CancelToken()
    with cancel_on_sigint(token), _progress(args, on_pipes=True) as progress:
        result = seed_grow(args.workspace, options, frames=args.frames.split(",") if args.frames else None,
                           force=args.force, progress=progress, cancel=token)
    for label, st in result.pairs.items():
        print(f"  {label:<14} seeds {st['seeds']:>4}  grown {st['grown']:>8}  kept {st['points']:>8}  "
              f"({st['seed_s'] + st['grow_s'] + st['check_s']:.1f} s)")
        if st["seeds"] == 0:
            print(f"warning: {label}: no seed survived of {st['seed_candidates']} candidates; does the depth range "
                  f"(import's --depth-range) or the seed volume (seed_xmin..seed_zmax, world mm) hold the subject?",
                  file=sys.stderr)
    if result.frames_skipped:
        print(f"  unchanged, kept: frames {', '.join(result.frames_skipped)}")
    return 0


def _reconstruct_options(args, *, force: bool | tuple[str, ...] | None = None):
    from dataclasses import replace

    from .mvs.registry import parse_matchers
    from .pipeline import ReconstructOptions

    capture = _capture_options(args)
    if force is None:
        force = _force(args)
    options = ReconstructOptions(frames=capture.frames, reader=capture.reader, missing=capture.missing,
                                 matchers=(parse_matchers(args.matchers)
                                           if args.matchers and args.matchers.strip() != "auto" else None),
                                 depth_range=tuple(args.depth_range) if args.depth_range else None,
                                 bbox=tuple(args.bbox) if args.bbox else None,
                                 max_image_size=size_or_none(args.max_image_size),
                                 allow_invalid_rig=args.allow_invalid_rig,
                                 gt=None if args.gt == "none" else args.gt, force=force)
    if args.poisson_depth:
        options = replace(options, meshing=replace(options.meshing, depth=args.poisson_depth))
    options = replace(options, hull=_hull_options(args))
    return options.validate()


def _force(args) -> bool | tuple[str, ...]:
    if args.force is None:
        return False
    return True if args.force == "all" else tuple(s.strip() for s in args.force.split(","))


def _frame_line(key: str, q: dict, total_s: float, ran: list[str]) -> str:
    line = (f"frame {key}: {q.get('fused_points', 0)} fused points, mesh {q.get('mesh_faces', 0)} faces "
            f"({'manifold' if q.get('manifold') else 'NOT manifold'}), {total_s:.1f} s; "
            f"ran {', '.join(ran) if ran else 'nothing (all stages unchanged)'}")
    if "mesh_accuracy_mm" in q:
        line += (f"; against ground truth: mesh accuracy {q['mesh_accuracy_mm']:.4f} mm, "
                 f"completeness {q['mesh_completeness_pct']:.2f} % within {q['mesh_completeness_within_mm']:g} mm, "
                 f"fused F1 {q['fused_f1_pct']:.2f} %")
    return line


def cmd_reconstruct(args) -> int:
    from .pipeline import reconstruct

    options = _reconstruct_options(args)
    token = CancelToken()
    with cancel_on_sigint(token), _progress(args, on_pipes=True) as progress:
        result = reconstruct(args.capture, args.output, options, progress=progress, cancel=token)
    for note in result.notes:
        print(f"note: {note}")
    for fr in result.frames:
        print(_frame_line(fr.key, fr.quality, fr.timings["total_s"],
                          [n for n, t in fr.timings["stages"].items() if t["ran"]]))
    print(f"manifest: {result.manifest}")
    return 0


def cmd_batch(args) -> int:
    import shlex

    from tqdm import tqdm

    from .cluster import BatchOptions, batch
    from .cluster.deliver import STAGE as DELIVER

    force = _force(args)
    force_deliver = force is True or DELIVER in (force or ())
    if isinstance(force, tuple):
        force = tuple(s for s in force if s != DELIVER) or False
    options = _reconstruct_options(args, force=force)
    settings = BatchOptions(frames=args.frame_spec, scheduler=args.scheduler, workers=args.workers,
                            threads_per_worker=args.threads_per_worker, retries=args.retries, deliver=args.deliver,
                            deliver_args=tuple(shlex.split(args.deliver_args or "")), force_deliver=force_deliver,
                            **({"deliver_command": args.deliver_command} if args.deliver_command else {}))

    def on_frame(entry: dict) -> None:
        if entry.get("status") == "failed":
            line = f"frame {entry['name']}: FAILED in {entry['stage']} ({entry['error']}); log: {entry['log']}"
        else:
            line = _frame_line(entry["name"], entry.get("quality", {}), entry["timings"]["total_s"], entry["ran"])
            line += f" [{entry['worker']}]"
            if entry.get("deliverable"):
                line += f"; deliverable {'written' if entry['delivered'] else 'unchanged'}: {entry['deliverable']}"
        tqdm.write(line)

    token = CancelToken()
    with cancel_on_sigint(token), _progress(args, on_pipes=True) as progress:
        try:
            summary = batch(args.capture, args.output, options, settings, progress=progress, cancel=token,
                            on_frame=on_frame, on_start=tqdm.write)
        except Cancelled:
            print(f"cancelled; the frames that finished are in {args.output / 'manifest.json'}, a rerun does the rest",
                  file=sys.stderr)
            return 130
    print(f"{len(summary.frames)} frame(s) done ({len(summary.skipped)} unchanged), {len(summary.failed)} failed, "
          f"in {summary.wall_s:.1f} s on {summary.workers} worker(s); manifest: {summary.manifest}")
    return 0 if not summary.failed else 3


def _volume_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("where the subject is (default: sparse points, else the cameras' common view)")
    g.add_argument("--depth-range", type=float, nargs=2, metavar=("MIN", "MAX"),
                   help="every image's depth range in mm along its optical axis")
    g.add_argument("--bbox", type=float, nargs=6, metavar=("XMIN", "YMIN", "ZMIN", "XMAX", "YMAX", "ZMAX"),
                   help="the working volume as a world box in mm (depth ranges of images without enough sparse "
                        "points come from it)")


def _reconstruct_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("capture", type=Path)
    p.add_argument("-o", "--output", type=Path, required=True, help="output folder (manifest.json, frame_<key>/)")
    p.add_argument("--matchers", default="auto",
                   help="auto (default): PatchMatch on every stereo camera and seed-and-grow on the stereo pairs; or a "
                        "comma list of patchmatch, seedgrow")
    _volume_args(p)
    p.add_argument("--max-image-size", type=int, help="match and fuse at this image size (fast preset; default and -1: "
                                                      "full size)")
    p.add_argument("--gt", default="auto", help="ground-truth mesh, or a folder with frame_<key>/mesh.ply, for the "
                                               "report's scores; 'auto' (default): the capture's ground_truth/ folder if "
                                               "any; 'none': no scores")
    p.add_argument("--force", nargs="?", const="all", default=None,
                   help="redo stages even if unchanged: all (no value) or a comma list of stages")
    p.add_argument("--poisson-depth", type=int, help="Poisson octree depth (default: from point spacing)")
    p.add_argument("--allow-invalid-rig", action="store_true", help="reconstruct even when the rig report has errors")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    _hull_args(p)


def _hull_args(p: argparse.ArgumentParser, *, stage: bool = True) -> None:
    g = p.add_argument_group("silhouettes and visual hull")
    g.add_argument("--silhouettes", choices=["auto", "threshold", "masks", "none"], default="auto",
                   help="auto (default): the masks given or named by workspace.json, else a dark backdrop's threshold "
                        "in the images that show one; none: no hull" + (" stage" if stage else ""))
    g.add_argument("--mask-dir", help="masks of the capture's images in COLMAP's convention (<dir>/<image name>.png, "
                                      "0 = background); undistorted like the images")
    g.add_argument("--backdrop-threshold", type=float, help="0..1 on the brightest channel (default: per image)")
    g.add_argument("--dilate-px", type=int, default=10)
    g.add_argument("--erode-px", type=int, default=7)
    g.add_argument("--hull-voxel", type=float, help="mm (default: four pixel footprints)")
    g.add_argument("--hull-tolerance", type=float, help="mm the hull is dilated by for every use (default: 2 voxels)")
    g.add_argument("--no-hull-bounds", action="store_true", help="do not bound the matchers' depths by the hull")
    if stage:
        g.add_argument("--no-hull-filter", action="store_true", help="keep fused points outside the hull")
        g.add_argument("--no-hull-trim", action="store_true", help="keep mesh faces outside the hull")


def _hull_options(args):
    from .volume.stage import HullStageOptions

    return HullStageOptions(silhouettes=args.silhouettes, mask_dir=args.mask_dir, threshold=args.backdrop_threshold,
                            dilate_px=args.dilate_px, erode_px=args.erode_px, voxel_mm=args.hull_voxel,
                            tolerance_mm=args.hull_tolerance, bound_depths=not args.no_hull_bounds,
                            filter_points=not getattr(args, "no_hull_filter", False),
                            trim_mesh=not getattr(args, "no_hull_trim", False)).validate()


def cmd_hull(args) -> int:
    from .rig.capture import load_capture
    from .volume.stage import MESH, run_hull_stage
    from .workspace import DenseWorkspace

    options = _hull_options(args)
    ws = DenseWorkspace(args.workspace)
    cameras = None
    if args.capture:
        cameras = {c.name: c for c in load_capture(args.capture, _capture_options(args)).rig.cameras}
    out = args.output or args.workspace.parent
    out.mkdir(parents=True, exist_ok=True)
    stats = run_hull_stage(ws, out, options, cameras=cameras, max_image_size=size_or_none(args.max_image_size))
    if stats["silhouettes"] < 2:
        print(f"no hull: {stats['silhouettes']} image(s) with a silhouette (source {stats['source']})", file=sys.stderr)
        return 0
    print(f"hull: {stats['silhouettes']} silhouettes ({stats['source']}, {stats['border_cut']} cut by the border), "
          f"voxel {stats['voxel_mm']:.3g} mm -> {out / MESH}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="colmap-bridge", description="Calibrated multi-camera captures -> COLMAP.")
    parser.add_argument("--version", action="version", version=f"colmap-bridge {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("validate-rig", help="read a capture's calibration and print the rig report")
    p.add_argument("capture", type=Path)
    p.add_argument("--json", type=Path, help="also write the report as JSON here")
    p.add_argument("--working-radius", type=float, help="radius of the working volume in mm (default: from the rig)")
    p.add_argument("--bbox", type=float, nargs=6, metavar=("XMIN", "YMIN", "ZMIN", "XMAX", "YMAX", "ZMAX"),
                   help="the working volume as a world box in mm (default: where the cameras' views meet)")
    _reader_args(p)
    p.set_defaults(func=cmd_validate_rig)

    p = sub.add_parser("describe-rig", help="write the capture's rig as an editable rig.toml")
    p.add_argument("capture", type=Path)
    p.add_argument("-o", "--output", type=Path, required=True)
    _reader_args(p)
    p.set_defaults(func=cmd_describe_rig)

    p = sub.add_parser("import-rig", help="capture -> COLMAP dense workspace with the calibrated poses fixed")
    p.add_argument("capture", type=Path)
    p.add_argument("-o", "--output", type=Path, required=True, help="workspace folder (replaced atomically)")
    p.add_argument("--working-radius", type=float, help="radius of the working volume in mm (default: from the rig)")
    p.add_argument("--max-features", type=int, default=8192, help="SIFT features per image for the sparse points")
    p.add_argument("--allow-invalid-rig", action="store_true", help="import even when the rig report has errors")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    _volume_args(p)
    _reader_args(p)
    p.set_defaults(func=cmd_import_rig)

    p = sub.add_parser("patch-match", help="PatchMatch depth and normal maps for a dense workspace (CPU or CUDA)")
    p.add_argument("workspace", type=Path)
    p.add_argument("--backend", choices=["auto", "cpu", "cuda"], default="auto",
                   help="auto: COLMAP's CUDA PatchMatch when the CUDA build of pycolmap and a GPU are there, else ours")
    p.add_argument("--window-radius", type=int, default=4)
    p.add_argument("--window-step", type=int, default=2)
    p.add_argument("--num-iterations", type=int, default=5)
    p.add_argument("--no-geom-consistency", action="store_true", help="photometric pass only")
    p.add_argument("--max-image-size", type=int, help="downscale larger images to this (the fast preset; default and "
                                                      "-1: full size)")
    p.add_argument("--depth-min", type=float, help="mm; default (or -1) from the sparse points; give both or neither")
    p.add_argument("--depth-max", type=float)
    p.add_argument("--filter-min-num-consistent", type=int, default=1,
                   help="sources that must confirm a pixel (1 keeps what only the vertical partner sees)")
    p.add_argument("--force", action="store_true", help="recompute maps that already exist")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_patch_match)

    p = sub.add_parser("hull", help="silhouettes of a dense workspace's images -> visual hull (hull.ply) and the "
                                    "matchers' per-pixel depth bounds")
    p.add_argument("workspace", type=Path)
    p.add_argument("-o", "--output", type=Path, help="folder for hull.ply (default: the workspace's parent)")
    p.add_argument("--capture", type=Path, help="the capture the workspace came from: its calibration undistorts "
                                                "--mask-dir's masks like the images")
    p.add_argument("--max-image-size", type=int, help="size the matchers will run at (for the depth bounds)")
    _hull_args(p, stage=False)
    _reader_args(p, frames=False)
    p.set_defaults(func=cmd_hull)

    p = sub.add_parser("seed-grow", help="seed-and-grow depth maps for the stereo pairs of a dense workspace")
    p.add_argument("workspace", type=Path)
    p.add_argument("--params", type=Path, help="parameter file with the legacy names (seed_xmin ... growchi2sigmalimit)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="override one option (repeatable)")
    p.add_argument("--frames", help="comma-separated frame names (default: all)")
    p.add_argument("--force", action="store_true", help="recompute frames whose maps exist with the same options")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_seed_grow)

    p = sub.add_parser("reconstruct", help="capture -> per-frame workspace, fused cloud, mesh and quality report")
    _reconstruct_args(p)
    _reader_args(p)
    p.set_defaults(func=cmd_reconstruct)

    p = sub.add_parser("batch", help="reconstruct the frames of a capture as tasks on a Dask cluster (this "
                                     "machine's cores by default), optionally each followed by the add-on's process")
    _reconstruct_args(p)
    _reader_args(p, frames=False)
    g = p.add_argument_group("scheduling")
    g.add_argument("--frames", dest="frame_spec", metavar="SPEC",
                   help="frames to run: keys and ranges, e.g. 000-099,120 (default: all)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (tcp://host:8786); default: a "
                                                         "LocalCluster on this machine")
    g.add_argument("--workers", type=int, help="LocalCluster workers (default: from the cores and the frames)")
    g.add_argument("--threads-per-worker", type=int, metavar="T",
                   help="threads one frame uses (numba, OpenMP, BLAS, OpenCV); workers x T <= cores by default")
    g.add_argument("--retries", type=int, default=2, metavar="R",
                   help="more attempts for a frame that fails or whose worker dies (default %(default)s)")
    g.add_argument("--deliver", type=Path, metavar="DIR",
                   help="after each frame, the add-on's headless process into DIR/frame_<key>/ (needs bpy); "
                        "--force deliver redoes deliverables that are up to date")
    g.add_argument("--deliver-args", metavar="ARGS", help="more arguments for process, e.g. '--resolution 2048'")
    g.add_argument("--deliver-command", metavar="TEMPLATE",
                   help="the deliver command, with {python} {frame_dir} {target} {frame}; default: "
                        "'{python} -m blender_addon process {frame_dir} -o {target} --frames {frame}' "
                        "(Blender itself: 'blender -b -c colmap_bridge process ...')")
    p.set_defaults(func=cmd_batch)

    p = sub.add_parser("evaluate", help="score a point cloud, mesh or depth map against ground truth")
    p.add_argument("input", type=Path, help="a .ply point cloud or mesh, or a depth map (.exr, COLMAP .bin)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--gt", type=Path, help="ground-truth mesh (.ply, mm; face property stereo_views limits it to what "
                                           "two stereo cameras saw)")
    g.add_argument("--gt-depth", type=Path, help="ground-truth depth map of the same camera (.exr or .bin)")
    p.add_argument("--mask", type=Path, help="with --gt-depth: only pixels where this image is non-zero count")
    p.add_argument("--tolerance", type=float, help="mm (default 0.5 for surfaces, 1.0 for depth maps)")
    p.add_argument("--all-ground-truth", action="store_true", help="count ground truth no two stereo cameras saw")
    p.add_argument("--json", type=Path, help="write the scores as JSON here")
    p.add_argument("--heatmap", type=Path, help="write an error picture (PNG) here")
    p.add_argument("--heatmap-max", type=float, default=1.0, help="mm shown as the hottest colour")
    p.set_defaults(func=cmd_evaluate)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except BridgeError as e:
        for line in getattr(e, "lines", None) or [str(e)]:  # a capture check: one line per problem
            print(f"error: {line}", file=sys.stderr)
        return 2
    except (Cancelled, KeyboardInterrupt):
        print("cancelled; nothing was written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
