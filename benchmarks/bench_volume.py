"""Silhouettes, visual hull and space carving, measured on the sample, its textureless variant
and Middlebury's dinoSparseRing (the copy in tests/data/middlebury: 16 views at 640x480).

    .venv/bin/python benchmarks/bench_volume.py [--only sample,pipeline,floaters,textureless,dino,dino-pipeline]
        [--pm-size 640] [--floaters-size 640] [--textureless-width 640] [--voxel 0.5] [--dino-size N]

Prints one table. Every timing comes with the load average and the process CPU time: the
machine is shared. Figures:
- sample: share of the true surface outside the visual hull by more than one voxel (must be 0),
  the hull's looseness, its build time;
- pipeline (the sample imported, matched at ``--pm-size``): PatchMatch seconds per image and share
  of wrong depths (> 2 mm, over pixels another stereo camera also sees) without and with the
  hull's depth bounds; fused precision within 0.5 mm without the hull, with the fused-point filter,
  and with bounds and filter, and the recall lost (target: at most 0.2 %);
- textureless: the generator's ``textureless`` variant of the sample (uniform albedo, the
  projectors as plain lamps; rendered once with Blender Cycles into build/samples/ at
  ``--textureless-width``): share of the true surface (seen by two stereo cameras) within 1 mm
  of the hull, of PatchMatch's fused cloud, of the carving matcher's and of both fused; carving
  time at ``--voxel``;
- dino: the hull by the set's recipe and by the default rule, and library-level carving: share
  of the surface inside the README's bounding box (+5 mm), share of each good-silhouette view's
  foreground covered;
- dino-pipeline: the same two shares for the fused cloud of PatchMatch without the hull, with it
  (bounds + filter), of carving alone, and of PatchMatch + carving;
- floaters: the small analytic rig (samples.synthetic, 640x512) with speckled spheres beside the
  subject (``clutter``) and the subject's own masks: fused precision at 0.5 mm against the subject
  before and after the hull's fused-point filter, and the recall it costs (target: at most 0.2 %),
  PatchMatch and fusion at ``--floaters-size``. (The sample itself has no floaters outside its
  hull: everything there is the subject.)
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from colmap_bridge.calibration import ReaderOptions, read_calibration  # noqa: E402
from colmap_bridge.calibration.options import LengthUnit  # noqa: E402
from colmap_bridge.evaluate.distance import MeshDistance, sample_surface  # noqa: E402
from colmap_bridge.meshio import read_ply  # noqa: E402
from colmap_bridge.volume import (CarveOptions, HullOptions, PinholeCamera, SilhouetteOptions,  # noqa: E402
                                  space_carve, threshold_silhouette, visual_hull)
from colmap_bridge.volume.raster import rasterize  # noqa: E402

SAMPLE = REPO / "samples" / "face_rig"
# the copy the tests carry (all 16 views at 640x480); never ../shared
DINO = REPO / "tests" / "data" / "middlebury" / "dinoSparseRing"
ROWS: list[tuple[str, str, str]] = []


class Clock:
    def __enter__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self.wall
        self.cpu = time.process_time() - self.cpu
        self.load = os.getloadavg()[0]

    def __str__(self):
        return f"{self.wall:.1f} s wall, {self.cpu:.1f} s CPU, load {self.load:.1f}"


def row(what: str, value: str, note: str = "") -> None:
    ROWS.append((what, value, note))
    print(f"  {what}: {value}  {note}", flush=True)


def undistort(cam, image: np.ndarray) -> tuple[PinholeCamera, np.ndarray]:
    """The pinhole camera with the calibrated K, and the image resampled into it."""
    h, w = image.shape[:2]
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    xu = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy], axis=-1).reshape(-1, 2)
    uv = cam.normalized_to_pixels(xu).reshape(h, w, 2).astype(np.float32) - 0.5
    out = cv2.remap(image, uv[..., 0], uv[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    pin = PinholeCamera(K=cam.K, R=cam.rotation, t=cam.translation, width=w, height=h, name=cam.name)
    return pin, out


def sample_cameras():
    cams = {}
    for f in sorted((SAMPLE / "calib").glob("*.tka")):
        for c in read_calibration(f):
            cams[c.name] = c
    return cams


def ground_truth_mesh(sample: Path = SAMPLE) -> Path:
    """The true mesh of a generated sample: its own ground_truth/, else regenerated from sample.json."""
    own = sample / "ground_truth" / "frame_000" / "mesh.ply"
    if own.is_file():
        return own
    from samples.generator.ground_truth import ensure_ground_truth

    return ensure_ground_truth(sample) / "ground_truth" / "frame_000" / "mesh.ply"


def ground_truth(sample: Path = SAMPLE):
    ply = read_ply(ground_truth_mesh(sample))
    v = ply["vertex"]
    verts = np.stack([v["x"], v["y"], v["z"]], axis=1)
    return verts, ply["face"]["vertex_indices"].astype(np.int64), ply["face"]["stereo_views"]


def surface_points(verts, faces, spacing):
    return sample_surface(verts, faces, spacing)[0]


def within(recon_v, recon_f, gt_v, gt_f, seen, tol=1.0, spacing=0.3, max_points=20_000):
    """(share of the true surface seen by two stereo cameras within ``tol`` of the reconstruction,
    share of the reconstruction near that surface within ``tol`` of the true surface)."""
    from scipy.spatial import cKDTree

    gt = surface_points(gt_v, gt_f[seen], spacing)
    rec = surface_points(recon_v, recon_f, 0.5)
    # bounded queries: an unbounded nearest-neighbour search from far points is very slow
    recall = float(np.mean(np.isfinite(cKDTree(rec).query(gt, distance_upper_bound=tol)[0])))
    near = rec[np.isfinite(cKDTree(gt).query(rec, distance_upper_bound=5.0)[0])]  # facing the cameras
    near = near[np.random.default_rng(0).permutation(len(near))[:max_points]]
    precision = float(np.mean(MeshDistance(gt_v, gt_f).query(near) <= tol))
    return 100 * recall, 100 * precision


def bench_sample(voxel: float) -> None:
    print("\n== sample capture: visual hull from the six cameras' silhouettes")
    cams = sample_cameras()
    pins, sils = [], []
    for path in sorted((SAMPLE / "frame_000").glob("*.png")):
        name = path.stem.split("_")[1]
        pin, img = undistort(cams[name], cv2.imread(str(path), cv2.IMREAD_UNCHANGED))
        pins.append(pin)
        sils.append(threshold_silhouette(img))
    verts, faces, views = ground_truth()
    lo, hi = verts.min(axis=0) - 60, verts.max(axis=0) + 60  # a working box well beyond the head
    with Clock() as clk:
        hull = visual_hull(pins, sils, lo, hi, HullOptions(voxel_mm=voxel))
        hv, hf = hull.mesh()
    pts = surface_points(verts, faces, 0.5)
    f = hull.field(pts)
    row("sample: true surface outside the hull by > 1 voxel", f"{100 * np.mean(f < -hull.voxel_mm):.4f} %",
        f"({len(pts)} points; worst {max(0.0, -f.min()):.3f} mm outside; voxel {hull.voxel_mm} mm)")
    seen = surface_points(verts, faces[views >= 2], 0.5)
    from scipy.spatial import cKDTree
    d = cKDTree(hv).query(seen)[0]
    row("sample: hull to true surface seen by 2 stereo cameras", f"median {np.median(d):.1f} mm, 90 % {np.percentile(d, 90):.1f} mm",
        f"hull build + mesh {clk}; {len(hf)} faces")


def _cloud_scores(xyz, gt_dist, gt_pts, tol=0.5):
    """(precision: % of fused points within ``tol`` of the true surface, recall: % of the true surface
    seen by two stereo cameras within ``tol`` of a fused point)."""
    from scipy.spatial import cKDTree

    if len(xyz) == 0:
        return 0.0, 0.0
    precision = 100 * float(np.mean(gt_dist.query(xyz) <= tol))
    recall = 100 * float(np.mean(np.isfinite(cKDTree(xyz).query(gt_pts, distance_upper_bound=tol)[0])))
    return precision, recall


def _patch_match_rows(tag: str, label: str, ws_path: Path, gt_mesh: Path, options) -> None:
    """PatchMatch over the workspace: seconds per image, wrong depths (> 2 mm) against the truth."""
    from colmap_bridge.evaluate.workspace_depth import score_workspace_depth_maps
    from colmap_bridge.mvs.patchmatch import patch_match

    with Clock() as clk:
        timings = patch_match(ws_path, options, force=True)
    scores = score_workspace_depth_maps(ws_path, gt_mesh, max_image_size=options.max_image_size)
    per_image = np.mean([t.photometric_s + t.geometric_s for t in timings])
    wrong = np.mean([scores[t.name][0].outliers_pct for t in timings])
    valid = np.mean([scores[t.name][0].valid_within_pct for t in timings])
    row(f"{tag}: PatchMatch {label}", f"{per_image:.2f} s per image, {wrong:.2f} % wrong (> 2 mm)",
        f"valid within 1 mm {valid:.1f} %; {len(timings)} images; {clk}")


def _prepare(sample: Path, tmp: Path) -> Path:
    """The capture imported into a workspace."""
    from colmap_bridge import import_rig

    ws_path = tmp / "ws"
    import_rig(sample, ws_path)
    return ws_path


def _compile(ws_path: Path) -> None:
    """numba's kernels compiled (and cached) on a small run, so that no timing includes it."""
    from colmap_bridge.mvs.patchmatch import PatchMatchOptions, patch_match

    patch_match(ws_path, PatchMatchOptions(max_image_size=160, num_iterations=1), force=True)


def _hull_stage(tag: str, sample: Path, ws_path: Path, size: int, options=None):
    from colmap_bridge.rig.capture import load_capture
    from colmap_bridge.volume.stage import HullStageOptions, load_workspace_hull, run_hull_stage
    from colmap_bridge.workspace import DenseWorkspace

    ws = DenseWorkspace(ws_path)
    cams = {c.name: c for c in load_capture(sample).rig.cameras}
    with Clock() as clk:
        st = run_hull_stage(ws, ws_path.parent, options or HullStageOptions(), cameras=cams, max_image_size=size)
    row(f"{tag}: hull stage", f"{st['silhouettes']} silhouettes ({st['border_cut']} cut by the border), "
        f"voxel {st['voxel_mm']:.2f} mm", f"{clk}")
    return load_workspace_hull(ws)


def bench_pipeline(size: int) -> None:
    """The hull's uses where the pipeline puts them, on the sample (see the module docstring)."""
    import tempfile

    from colmap_bridge.fusion import FusionOptions
    from colmap_bridge.fusion.fuse import fuse_and_clean
    from colmap_bridge.mvs.patchmatch import PatchMatchOptions
    from colmap_bridge.volume.stage import filter_cloud

    print(f"\n== pipeline on the sample at {size} px: PatchMatch and fusion without and with the hull")
    gt_mesh = ground_truth_mesh(SAMPLE)
    verts, faces, views = ground_truth()
    gt_dist = MeshDistance(verts, faces)
    gt_pts = surface_points(verts, faces[views >= 2], 0.3)
    with tempfile.TemporaryDirectory() as tmp:
        ws_path = _prepare(SAMPLE, Path(tmp))
        _compile(ws_path)
        options = PatchMatchOptions(max_image_size=size)
        fusion = FusionOptions(max_image_size=size)
        _patch_match_rows("sample", "without hull", ws_path, gt_mesh, options)
        plain, _ = fuse_and_clean(ws_path, ("patchmatch",), fusion)
        hull = _hull_stage("sample", SAMPLE, ws_path, size)
        _patch_match_rows("sample", "with hull bounds", ws_path, gt_mesh, options)
        bounded, _ = fuse_and_clean(ws_path, ("patchmatch",), fusion)
    p0, r0 = _cloud_scores(plain.xyz, gt_dist, gt_pts)
    row("sample: fused, without hull", f"precision {p0:.2f} %", f"recall {r0:.2f} % (both at 0.5 mm); {len(plain)} points")
    for label, cloud in (("filter only", plain), ("bounds + filter", bounded)):
        kept, st = filter_cloud(hull, cloud)
        p, r = _cloud_scores(kept.xyz, gt_dist, gt_pts)
        row(f"sample: fused, {label}", f"precision {p:.2f} % ({p - p0:+.2f})",
            f"recall {r:.2f} % ({r - r0:+.2f}; target >= -0.2); {st['outside_hull']} of {len(cloud)} points outside "
            f"the hull (+{st['hull_tolerance_mm']:.2f} mm) dropped")


def _ellipsoid_seen_points(scene, cameras, spacing: float = 0.3) -> np.ndarray:
    """Points of the analytic subject's surface that two stereo cameras see (a convex surface: a
    point is seen where it faces the camera and projects inside the image)."""
    n = int(4 * np.pi * max(scene.axes) ** 2 / spacing**2)
    d = np.random.default_rng(0).normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = np.asarray(scene.centre) + d * np.asarray(scene.axes)
    normal = scene.normal(pts)
    seen = np.zeros(len(pts), int)
    for cam in cameras:
        facing = np.einsum("ij,ij->i", normal, cam.center - pts) > 0
        xc = pts @ cam.rotation.T + cam.translation
        uv = xc @ cam.K.T
        u, v = uv[:, 0] / uv[:, 2], uv[:, 1] / uv[:, 2]
        seen += facing & (u >= 0) & (v >= 0) & (u < cam.width) & (v < cam.height)
    return pts[seen >= 2]


def bench_floaters(size: int, clutter: int = 4) -> None:
    """Fused precision before and after the hull filter where there are real floaters."""
    import tempfile

    from colmap_bridge.fusion import FusionOptions
    from colmap_bridge.fusion.fuse import fuse_and_clean
    from colmap_bridge.mvs.patchmatch import PatchMatchOptions
    from colmap_bridge.rig.capture import load_capture
    from colmap_bridge.volume.stage import HullStageOptions, filter_cloud
    from samples.synthetic import Ellipsoid, synthesize_capture
    from tests.fixtures.meshes import ellipsoid_mesh

    print(f"\n== floaters: the analytic rig with {clutter} spheres beside the subject, matched at {size} px")
    scene = Ellipsoid()
    gt_dist = MeshDistance(*ellipsoid_mesh(scene, 240, 480))
    with tempfile.TemporaryDirectory() as tmp:
        cap = synthesize_capture(Path(tmp) / "cap", width=640, height=512, clutter=clutter)
        gt_pts = _ellipsoid_seen_points(scene, load_capture(cap).rig.stereo_cameras)
        ws_path = _prepare(cap, Path(tmp))
        _compile(ws_path)
        from colmap_bridge.mvs.patchmatch import patch_match

        with Clock() as clk:
            patch_match(ws_path, PatchMatchOptions(max_image_size=size), force=True)
        row("floaters: PatchMatch", f"{clk}", "")
        cloud, _ = fuse_and_clean(ws_path, ("patchmatch",), FusionOptions(max_image_size=size))
        masks = HullStageOptions(silhouettes="masks", mask_dir=str(cap / "masks"))
        hull = _hull_stage("floaters", cap, ws_path, size, masks)
        with Clock() as clk:
            patch_match(ws_path, PatchMatchOptions(max_image_size=size), force=True)
        row("floaters: PatchMatch with hull bounds", f"{clk}", "")
        bounded, _ = fuse_and_clean(ws_path, ("patchmatch",), FusionOptions(max_image_size=size))
    p0, r0 = _cloud_scores(cloud.xyz, gt_dist, gt_pts)
    far = float(np.mean(gt_dist.query(cloud.xyz) > 2.0) * 100)
    row("floaters: fused, without hull", f"precision {p0:.2f} %",
        f"recall {r0:.2f} % (both at 0.5 mm); {far:.2f} % of {len(cloud)} points > 2 mm off the subject")
    for label, c in (("filter only", cloud), ("bounds + filter", bounded)):
        kept, st = filter_cloud(hull, c)
        p, r = _cloud_scores(kept.xyz, gt_dist, gt_pts)
        far = float(np.mean(gt_dist.query(kept.xyz) > 2.0) * 100)
        row(f"floaters: fused, {label}", f"precision {p:.2f} % ({p - p0:+.2f})",
            f"recall {r:.2f} % ({r - r0:+.2f}; target >= -0.2); {far:.2f} % > 2 mm off; {st['outside_hull']} of "
            f"{len(c)} points outside the hull (+{st['hull_tolerance_mm']:.2f} mm) dropped")


def textureless_sample(width: int) -> Path:
    """The sample's textureless variant (the generator's ``textureless`` option: uniform albedo,
    projectors as plain lamps) at ``width``, rendered once with Blender Cycles into build/."""
    from samples.generator.generate import generate
    from samples.generator.ground_truth import settings_of

    from colmap_bridge import atomic

    base = settings_of(SAMPLE)
    height = round(base.height * width / base.width)
    out = REPO / "build" / "samples" / f"face_textureless_{width}x{height}"
    if not (out / "sample.json").is_file():
        with Clock() as clk, atomic.atomic_dir(out) as tmp:
            generate(tmp, replace(base, textureless=True, width=width, height=height, image_format="png"))
        print(f"  rendered {out.name}: {clk}", flush=True)
    return out


def bench_textureless(width: int, voxel: float, size: int) -> None:
    """PatchMatch alone, carving alone and both fused, on the textureless variant (module docstring)."""
    import tempfile

    from colmap_bridge.fusion import FusionOptions
    from colmap_bridge.fusion.fuse import fuse_and_clean
    from colmap_bridge.mvs.patchmatch import PatchMatchOptions
    from colmap_bridge.volume.matcher import CarveMatcherOptions, run_carve

    print(f"\n== textureless sample ({width} px wide, matched at {size} px): PatchMatch, carving, both")
    sample = textureless_sample(width)
    gt_mesh = ground_truth_mesh(sample)
    verts, faces, views = ground_truth(sample)
    gt_dist = MeshDistance(verts, faces)
    gt_pts = surface_points(verts, faces[views >= 2], 0.3)
    with tempfile.TemporaryDirectory() as tmp:
        ws_path = _prepare(sample, Path(tmp))
        # no texture, no sparse points: the hull (in the rig's working volume) gives PatchMatch its range
        hull = _hull_stage("textureless", sample, ws_path, size)
        _compile(ws_path)
        hv, hf = hull.mesh()
        rec, prec = within(hv, hf, verts, faces, views >= 2)
        row("textureless: hull alone, true surface within 1 mm", f"{rec:.1f} %", f"precision {prec:.1f} %")
        _patch_match_rows("textureless", "with hull bounds", ws_path, gt_mesh, PatchMatchOptions(max_image_size=size))
        with Clock() as clk:
            # the rendered cameras record the same radiance: the shading (patch) test may run
            st = run_carve(ws_path, CarveMatcherOptions(voxel_mm=voxel, max_image_size=size, patch_px=2.5))
        row(f"textureless: carving at {voxel} mm voxels", f"{clk}",
            f"{st['voxels'] / 1e6:.1f} M voxels left; removed per pass {st['removed_per_pass']}; "
            f"footprint threshold {st['threshold'] * 255:.2f} DN; patch test from the noise {st['noise'] * 255:.2f} DN")
        fusion = FusionOptions(max_image_size=size)
        for label, matchers in (("PatchMatch alone", ("patchmatch",)), ("carving alone", ("carve",)),
                                ("PatchMatch + carving", ("patchmatch", "carve"))):
            cloud, _ = fuse_and_clean(ws_path, matchers, fusion)
            p, r = _cloud_scores(cloud.xyz, gt_dist, gt_pts, tol=1.0)
            row(f"textureless: fused, {label}", f"true surface within 1 mm {r:.1f} %",
                f"precision (1 mm) {p:.1f} %; {len(cloud)} points; target for carving >= 85 %")


def read_dino(root: Path):
    cams = read_calibration(root / "dinoSR_par.txt", ReaderOptions(krt_unit=LengthUnit.M))
    good = set((root / "dinoSR_good_silhouette_images.txt").read_text().split())
    pins, imgs, names = [], [], []
    for c in cams:
        img = cv2.imread(str(root / c.image_name))
        pins.append(PinholeCamera(K=c.K, R=c.rotation, t=c.translation, width=img.shape[1], height=img.shape[0],
                                  name=c.image_name))
        imgs.append(img)
        names.append(c.image_name)
    return pins, imgs, names, good


DINO_BOX = (np.array([-0.061897, -0.018874, -0.057845]) * 1000, np.array([0.010897, 0.068227, 0.015495]) * 1000)


def bench_dino(root: Path, voxel: float, kappa: float) -> None:
    print(f"\n== dinoSparseRing ({root})")
    pins, imgs, names, good = read_dino(root)
    lo, hi = DINO_BOX
    box_lo, box_hi = lo - 5, hi + 5
    work_lo, work_hi = lo - 60, hi + 60  # a loose working box: the hull must find the object itself
    # the set's recipe is for its 640-pixel images: the morphology scales with the images' width
    k = pins[0].width / 640
    dilate, erode = round(10 * k), round(7 * k)
    recipe = SilhouetteOptions(threshold=0.19, dilate_px=dilate, erode_px=erode)
    for label, opts in ((f"README recipe (0.19, dilate {dilate}, erode {erode})", recipe),
                        ("default rule", SilhouetteOptions())):
        sils = [threshold_silhouette(im, opts) if n in good else None for im, n in zip(imgs, names)]
        with Clock() as clk:
            hull = visual_hull(pins, sils, work_lo, work_hi, HullOptions(voxel_mm=voxel))
            hv, hf = hull.mesh()
        inside = np.all((hv >= box_lo) & (hv <= box_hi), axis=1).mean()
        row(f"dino hull, {label}: surface inside box + 5 mm", f"{100 * inside:.1f} %", f"{clk}")
        cover = [100 * np.mean(rasterize(p, hv, hf)[2][s] >= 0) for p, s in zip(pins, sils) if s is not None]
        row(f"dino hull, {label}: good-silhouette foreground covered", f"min {min(cover):.1f} %, mean {np.mean(cover):.1f} %",
            "(the rest: where other views' silhouettes disagree)")
        if label == "default rule":
            grey = [cv2.cvtColor(im, cv2.COLOR_BGR2RGB) for im in imgs]
            with Clock() as clk:
                res = space_carve(pins, grey, hull, CarveOptions(voxel_mm=voxel, kappa=kappa), silhouettes=sils)
            cv_, cf = res.mesh()
            inside = np.all((cv_ >= box_lo) & (cv_ <= box_hi), axis=1).mean()
            row(f"dino carved ({voxel} mm, kappa {kappa}): surface inside box + 5 mm", f"{100 * inside:.1f} %",
                f"{clk}; passes {res.passes}; threshold {res.threshold * 255:.2f} DN")
            cover = []
            for pin, sil, n in zip(pins, sils, names):
                if sil is None:
                    continue
                _, _, ids = rasterize(pin, cv_, cf)
                cover.append(100 * np.mean(ids[sil] >= 0))
            row("dino carved: good-silhouette foreground covered", f"min {min(cover):.1f} %, mean {np.mean(cover):.1f} %",
                "(per image: " + " ".join(f"{c:.0f}" for c in cover) + ")")


def _foreground_covered(cloud_xyz, pins, sils) -> list[float]:
    """Per good-silhouette view: % of its silhouette's pixels that a fused point lands on (points
    splatted to their pixel, gaps of one pixel closed: the cloud is about one point per pixel)."""
    out = []
    for pin, sil in zip(pins, sils):
        uv, z = pin.project(cloud_xyz)
        ok = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 1] >= 0) & (uv[:, 0] < pin.width) & (uv[:, 1] < pin.height)
        hit = np.zeros(sil.shape, np.uint8)
        hit[uv[ok, 1].astype(int), uv[ok, 0].astype(int)] = 1
        hit = cv2.morphologyEx(hit, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)) > 0
        out.append(100 * float(np.mean(hit[sil])))
    return out


def bench_dino_pipeline(root: Path, size: int | None) -> None:
    """PatchMatch and fusion on the dino ring without the hull, with it (bounds + filter), and with
    carving fused as well: share of fused points in the box, share of each silhouette covered."""
    import tempfile

    from colmap_bridge import import_rig
    from colmap_bridge.fusion import FusionOptions
    from colmap_bridge.fusion.fuse import fuse_and_clean
    from colmap_bridge.mvs.patchmatch import PatchMatchOptions, patch_match
    from colmap_bridge.volume.matcher import CarveMatcherOptions, run_carve
    from colmap_bridge.volume.stage import HullStageOptions, filter_cloud, load_workspace_hull, run_hull_stage
    from colmap_bridge.workspace import DenseWorkspace

    print(f"\n== dinoSparseRing through PatchMatch and fusion ({root}, matched at {size or 'full'} px)")
    pins, imgs, names, good = read_dino(root)
    lo, hi = DINO_BOX
    box_lo, box_hi = lo - 5, hi + 5
    # the foreground each view should be covered by: the silhouette by the default rule (general)
    sils = [threshold_silhouette(im) for im, n in zip(imgs, names) if n in good]
    good_pins = [p for p, n in zip(pins, names) if n in good]

    def rows(label, cloud):
        xyz = cloud.xyz
        inside = 100 * float(np.all((xyz >= box_lo) & (xyz <= box_hi), axis=1).mean()) if len(xyz) else 0.0
        cover = _foreground_covered(xyz, good_pins, sils)
        row(f"dino fused, {label}", f"{inside:.1f} % of {len(xyz)} points inside box + 5 mm",
            f"foreground covered min {min(cover):.1f} %, mean {np.mean(cover):.1f} %")

    with tempfile.TemporaryDirectory() as tmp:
        ws_path = Path(tmp) / "ws"
        import_rig(root, ws_path)
        ws = DenseWorkspace(ws_path)
        # the reduced set's sparse model misses some views, so PatchMatch gets the depth range a user
        # would give: the cameras' depths of the README's box corners, the same with and without hull
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        depths = np.concatenate([pin.project(corners)[1] for pin in pins])
        options = PatchMatchOptions(max_image_size=size, depth_min=float(depths.min() * 0.9),
                                    depth_max=float(depths.max() * 1.1))
        fusion = FusionOptions(max_image_size=size)
        with Clock() as clk:
            patch_match(ws_path, options, force=True)
        print(f"  PatchMatch without hull {clk}; depths {options.depth_min:.0f}..{options.depth_max:.0f} mm", flush=True)
        rows("PatchMatch without hull", fuse_and_clean(ws_path, ("patchmatch",), fusion)[0])
        with Clock() as clk:
            st = run_hull_stage(ws, Path(tmp), HullStageOptions(), max_image_size=size)
        row("dino: hull stage", f"{st['silhouettes']} silhouettes ({st['source']}, {st['border_cut']} cut by the "
            f"border), voxel {st['voxel_mm']:.2f} mm", f"{clk}")
        hull = load_workspace_hull(ws)
        with Clock() as clk:
            patch_match(ws_path, options, force=True)
        print(f"  PatchMatch with hull bounds {clk}", flush=True)
        rows("PatchMatch with hull (bounds + filter)", filter_cloud(hull, fuse_and_clean(ws_path, ("patchmatch",), fusion)[0])[0])
        with Clock() as clk:
            cst = run_carve(ws_path, CarveMatcherOptions(max_image_size=size))
        row("dino: carving (matcher)", f"voxel {cst['voxel_mm']:.2f} mm, threshold {cst['threshold'] * 255:.1f} DN",
            f"{clk}; removed per pass {cst['removed_per_pass']}")
        rows("carving alone", fuse_and_clean(ws_path, ("carve",), fusion)[0])
        rows("PatchMatch + carving, with hull", filter_cloud(hull, fuse_and_clean(ws_path, ("patchmatch", "carve"), fusion)[0])[0])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", default="sample,pipeline,floaters,textureless,dino,dino-pipeline")
    ap.add_argument("--floaters-size", type=int, default=640, help="matching size of the floaters rows")
    ap.add_argument("--pm-size", type=int, default=640, help="image size the matchers run at in the pipeline rows")
    ap.add_argument("--textureless-width", type=int, default=640,
                    help="width the textureless variant is rendered at (Blender Cycles; 1280 is the sample's)")
    ap.add_argument("--voxel", type=float, default=0.5, help="carving voxel size (mm)")
    ap.add_argument("--hull-voxel", type=float, default=1.0)
    ap.add_argument("--dino", type=Path, default=DINO)
    ap.add_argument("--dino-size", type=int, default=None, help="image size the dino is matched at (default: its own)")
    ap.add_argument("--kappa", type=float, nargs="+", default=[1.0], help="carving kappa values for the dino")
    args = ap.parse_args()
    (REPO / "build").mkdir(exist_ok=True)
    import numba

    print(f"numba threads {numba.get_num_threads()}, load average {os.getloadavg()}")
    parts = args.only.split(",")
    if "sample" in parts:
        bench_sample(args.hull_voxel)
    if "pipeline" in parts:
        bench_pipeline(args.pm_size)
    if "floaters" in parts:
        bench_floaters(args.floaters_size)
    if "textureless" in parts:
        bench_textureless(args.textureless_width, args.voxel, min(args.pm_size, args.textureless_width))
    if "dino" in parts:
        for kappa in args.kappa:
            bench_dino(args.dino, args.voxel, kappa)
    if "dino-pipeline" in parts:
        bench_dino_pipeline(args.dino, args.dino_size)
    print("\n| measure | value | notes |\n|---|---|---|")
    for r in ROWS:
        print(f"| {r[0]} | {r[1]} | {r[2]} |")
    print(f"\npeak memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB, "
          f"load average at the end {os.getloadavg()}")


if __name__ == "__main__":
    main()
