"""One frame's stages: capture images -> workspace -> depth maps -> fused cloud -> mesh -> report.

Each frame has its own COLMAP workspace, so frames are independent units of work (a cluster
can schedule them separately); nothing here reads another frame's files.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .. import atomic
from ..cancel import CancelToken
from ..colmap_model.importer import ImportOptions, import_rig
from ..fusion import clean_cloud, fuse, read_fused, write_fused
from ..fusion.workspace import fused_maps
from ..meshing.mesh import mesh_cloud
from ..mvs.registry import matcher as registered
from ..progress import Progress, Steps
from ..report.build import build_report
from ..rig.capture import Capture, CaptureFrame, CaptureOptions
from ..volume import stage as hull_stage
from ..workspace import DenseWorkspace
from ..workspace.config import FUSION_CFG, PATCH_MATCH_CFG
from .matchers import frame_matchers, requested
from .options import ReconstructOptions
from .stages import StageRunner


@dataclass
class FrameResult:
    key: str
    folder: Path
    workspace: Path
    fused: Path
    mesh: Path
    report: Path
    quality: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    matchers: tuple[str, ...] = ()  # those that ran on this frame


def frame_folder(key: str) -> str:
    return f"frame_{key}"


def run_frame(capture: Capture, frame: CaptureFrame, out: Path, options: ReconstructOptions,
              matchers: tuple[str, ...] | None,
              *, gt_mesh: Path | None, up: np.ndarray, cancel: CancelToken, progress: Progress | None,
              log) -> FrameResult:
    folder = out / frame_folder(frame.key)
    ws_path = folder / "workspace"
    ws = DenseWorkspace(ws_path)
    runner = StageRunner(folder, force=options.force if isinstance(options.force, bool) else set(options.force),
                         cancel=cancel, log=lambda msg: log(f"frame {frame.key}: {msg}"))
    # the matchers are known once the workspace (its pairs) is: count the most there can be
    stages = ["import"] + _hull_stages(options) + list(requested(matchers)) + ["fusion", "cleanup", "mesh", "report"]
    steps = Steps(progress, f"frame {frame.key}", len(stages), "stage")

    # --- import: calibrated rig + this frame's images -> COLMAP workspace with sparse points
    steps.start("import")
    import_options = ImportOptions(capture=CaptureOptions(reader=options.reader, frames=(frame.key,),
                                                          missing=options.missing),
                                   sparse=options.sparse, working_radius_mm=options.working_radius_mm,
                                   allow_invalid_rig=options.allow_invalid_rig, depth_range=options.depth_range,
                                   bbox=options.bbox)
    runner.run("import", lambda resume: _import(capture, ws_path, import_options, cancel),
               inputs=list(capture.calibration_files) + list(frame.images.values()),
               params={"reader": asdict(options.reader), "sparse": asdict(options.sparse),
                       "working_radius_mm": options.working_radius_mm, "allow_invalid_rig": options.allow_invalid_rig,
                       "depth_range": options.depth_range, "bbox": options.bbox},
               outputs=[ws_path / "images", ws_path / "sparse", ws_path / PATCH_MATCH_CFG, ws_path / FUSION_CFG,
                        ws_path / "workspace.json"])
    steps.advance()
    # workspace.json: the pairs seed-and-grow matches, the depth ranges PatchMatch searches
    ws_inputs = [ws_path / "images", ws_path / "sparse", ws_path / PATCH_MATCH_CFG, ws_path / "workspace.json"]
    chosen = frame_matchers(ws, matchers)
    for warning in chosen.warnings:
        log(f"warning: {warning}")
    steps.advance(max(0, len(requested(matchers)) - len(chosen.names)))
    matchers = chosen.names

    # --- silhouettes -> visual hull, and the matchers' per-pixel depth bounds
    for name in _hull_stages(options):
        steps.start(name)
        runner.run(name, lambda resume: _hull(capture, ws, folder, options),
                   inputs=ws_inputs + [ws_path / "workspace.json"] + _mask_inputs(options),
                   params={"hull": asdict(options.hull), "max_image_size": options.patchmatch.max_image_size},
                   outputs=lambda: hull_stage.stage_outputs(ws, folder))
        steps.advance()
    ws_inputs = ws_inputs + _hull_inputs(ws, options, "bound_depths")

    # --- dense matching, one stage per matcher
    for name in matchers:
        steps.start(name)
        m, matcher_options = registered(name), options.matcher_options(name)
        runner.run(name, lambda resume: m.run(ws_path, matcher_options, resume=resume, progress=progress,
                                              cancel=cancel),
                   inputs=ws_inputs + m.extra_inputs(ws), params=asdict(matcher_options), outputs=lambda: m.outputs(ws))
        steps.advance()

    # --- fusion of every matcher's maps in one stereo_fusion call, then cleanup
    steps.start("fusion")
    raw = ws_path / "fused.ply"
    # confidence maps are optional (seed-and-grow without them counts every pixel as sure)
    map_inputs = [p for image, m in fused_maps(ws, matchers) for p in registered(m).map_files(ws, image)
                  if p.is_file() or "confidence_maps" not in p.parts]
    runner.run("fusion", lambda resume: _fusion(ws_path, raw, matchers, options, cancel),
               inputs=[ws_path / "images", ws_path / "sparse", ws_path / FUSION_CFG] + map_inputs,
               params={"matchers": list(matchers), "fusion": asdict(options.fusion)},
               outputs=[raw, Path(f"{raw}.vis")])
    steps.advance()
    steps.start("cleanup")
    fused = folder / "fused.ply"
    runner.run("cleanup", lambda resume: _cleanup(ws, raw, fused, options),
               inputs=[raw, Path(f"{raw}.vis"), ws_path / "sparse"] + _hull_inputs(ws, options, "filter_points"),
               params=asdict(options.cleanup) | _hull_params(options, "filter_points"),
               outputs=[fused, Path(f"{fused}.vis")])
    steps.advance()

    # --- meshing
    steps.start("mesh")
    mesh = folder / "mesh.ply"
    runner.run("mesh", lambda resume: _mesh(ws, fused, mesh, options),
               inputs=[fused, ws_path / "sparse"] + _hull_inputs(ws, options, "trim_mesh"),
               params=asdict(options.meshing) | _hull_params(options, "trim_mesh"), outputs=[mesh])
    steps.advance()

    # --- report
    steps.start("report")
    stats = {r.name: r.stats for r in runner.results}
    report_inputs = ([raw, fused, Path(f"{fused}.vis"), mesh, ws_path / "sparse"] + map_inputs
                     + ([gt_mesh] if gt_mesh else []) + _hull_inputs(ws, options))
    runner.run("report", lambda resume: _report(folder, ws, matchers, stats, up, gt_mesh, options, frame.key, raw),
               inputs=report_inputs, params={"report": asdict(options.report), "gt": str(gt_mesh) if gt_mesh else None,
                                             "up": [float(u) for u in up]},
               outputs=[folder / "report.json", folder / "report.html"])
    steps.advance()
    report = json.loads((folder / "report.json").read_text())
    timings = {r.name: {"seconds": round(r.seconds, 3), "cpu_s": round(r.cpu_seconds, 3), "ran": r.ran}
               for r in runner.results}
    timings_doc = {"stages": timings, "total_s": round(sum(t["seconds"] for t in timings.values()), 3),
                   "recorded_s": {r.name: round((runner.read_record(r.name) or {}).get("seconds", 0.0), 3)
                                  for r in runner.results}}
    atomic.write_text(folder / "timings.json", json.dumps(timings_doc, indent=2) + "\n")
    atomic.write_text(folder / "params.json", json.dumps({"frame": frame.key, "matchers": list(matchers),
                                                          "gt": str(gt_mesh) if gt_mesh else None,
                                                          "options": _frame_options(options)}, indent=2,
                                                         default=str) + "\n")
    return FrameResult(frame.key, folder, ws_path, fused, mesh, folder / "report.json", report.get("quality", {}),
                       timings_doc, tuple(matchers))



def _frame_options(options: ReconstructOptions) -> dict:
    """What made this frame's files: not which frames the run chose, nor what it forced, so the file is
    the same whether the frame ran alone, in a sequence or on a cluster."""
    d = options.to_dict()
    for run_only in ("frames", "force"):
        d.pop(run_only, None)
    return d

def _import(capture: Capture, ws: Path, import_options: ImportOptions, cancel: CancelToken) -> dict:
    result = import_rig(capture.root, ws, import_options, cancel=cancel)
    return {"sparse_points": result.num_points3D, "median_reprojection_px": result.median_reprojection_px}


def _fusion(ws: Path, raw: Path, matchers: tuple[str, ...], options: ReconstructOptions, cancel: CancelToken) -> dict:
    cloud, stats = fuse(ws, matchers, options.fusion, cancel=cancel)
    write_fused(raw, cloud)
    return stats


def _cleanup(ws: DenseWorkspace, raw: Path, fused: Path, options: ReconstructOptions) -> dict:
    cloud, hull_stats = _hull_filter(ws, read_fused(raw), options)
    cloud, stats = clean_cloud(cloud, ws.centres(), options.cleanup)
    write_fused(fused, cloud)
    return stats | hull_stats


def _mesh(ws: DenseWorkspace, fused: Path, mesh: Path, options: ReconstructOptions) -> dict:
    return mesh_cloud(fused, mesh, ws.stereo_views(), options.meshing) | _hull_trim(ws, mesh, options)


# --- the visual hull's stage and uses (volume/stage.py); each use is off when its switch is, or when
# the frame's silhouettes gave no hull
def _hull_stages(options: ReconstructOptions) -> list[str]:
    return ["hull"] if options.hull.enabled else []


def _hull_inputs(ws: DenseWorkspace, options: ReconstructOptions, use: str | None = None) -> list[Path]:
    """What a stage reads of the hull stage's files (nothing when the hull or this use is off)."""
    if not options.hull.enabled or (use is not None and not getattr(options.hull, use)):
        return []
    return hull_stage.stage_outputs(ws, ws.path.parent)


def _mask_inputs(options: ReconstructOptions) -> list[Path]:
    return [Path(options.hull.mask_dir)] if options.hull.enabled and options.hull.mask_dir else []


def _hull_params(options: ReconstructOptions, use: str) -> dict:
    return {f"hull_{use}": options.hull.enabled and getattr(options.hull, use),
            "hull_tolerance_mm": options.hull.tolerance_mm}


def _hull(capture: Capture, ws: DenseWorkspace, folder: Path, options: ReconstructOptions) -> dict:
    cameras = {c.name: c for c in capture.rig.cameras}
    return hull_stage.run_hull_stage(ws, folder, options.hull, cameras=cameras,
                                     max_image_size=options.patchmatch.max_image_size)


def _frame_hull(ws: DenseWorkspace, options: ReconstructOptions, use: str):
    if not (options.hull.enabled and getattr(options.hull, use)):
        return None
    return hull_stage.load_workspace_hull(ws, options.hull)


def _hull_filter(ws: DenseWorkspace, cloud, options: ReconstructOptions):
    hull = _frame_hull(ws, options, "filter_points")
    if hull is None:
        return cloud, {}
    return hull_stage.filter_cloud(hull, cloud, options.hull.tolerance_mm)


def _hull_trim(ws: DenseWorkspace, mesh: Path, options: ReconstructOptions) -> dict:
    hull = _frame_hull(ws, options, "trim_mesh")
    return {} if hull is None else hull_stage.trim_mesh_file(hull, mesh, options.hull.tolerance_mm)


def _report(folder: Path, ws: DenseWorkspace, matchers, stats: dict, up, gt_mesh, options: ReconstructOptions,
            key: str, raw: Path) -> dict:
    t0 = time.perf_counter()
    report = build_report(folder, ws, matchers, stats, up, gt_mesh=gt_mesh, options=options.report,
                          title=f"frame {key}", raw_fused=raw)
    return {"quality": report["quality"], "seconds": time.perf_counter() - t0}
