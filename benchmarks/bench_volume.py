"""Silhouettes, visual hull and space carving, measured on the sample, a textureless render of it,
and Middlebury's dinoSparseRing.

    .venv/bin/python benchmarks/bench_volume.py [--only sample,textureless,dino] [--voxel 0.5]
        [--dino /path/to/dinoSparseRing]

Prints one table. Every timing comes with the load average and the process CPU time: the
machine is shared. Figures:
- sample: share of the true surface outside the visual hull by more than one voxel (must be 0),
  the hull's looseness, its build time;
- textureless: the sample's head with uniform albedo and no speckle (Lambertian, lit by the two
  projectors as plain lamps), rendered through the undistorted cameras; share of the true
  surface (seen by two stereo cameras) within 1 mm of the carved surface, and of the hull alone;
  carving time at the voxel size;
- dino: silhouettes by the README's recipe and by the default rule; share of the hull's and of
  the carved surface inside the README's bounding box (+5 mm); share of each good-silhouette
  image's foreground the carved surface covers.
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import time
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
DINO = REPO.parent.parent / "shared" / "data" / "middlebury" / "dinoSparseRing"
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


def ground_truth():
    from samples.generator.ground_truth import ensure_ground_truth

    ply = read_ply(ensure_ground_truth(SAMPLE) / "ground_truth" / "frame_000" / "mesh.ply")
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


def lambert_render(cam: PinholeCamera, verts, faces, lights, *, albedo=0.7, ambient=0.03, supersample=2, noise=1.0,
                   seed=0) -> np.ndarray:
    s = supersample
    K = cam.K.copy()
    K[:2] *= s
    big = PinholeCamera(K=K, R=cam.R, t=cam.t, width=cam.width * s, height=cam.height * s)
    _, _, ids = rasterize(big, verts, faces)
    tri = verts[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    centre = tri.mean(axis=1)
    n *= np.sign(np.einsum("ij,ij->i", n, cam.centre - centre))[:, None]  # the side this camera sees
    shade = np.full(len(faces), ambient)
    for p in lights:
        l_vec = p - centre
        dist = np.linalg.norm(l_vec, axis=1)
        shade += np.clip(np.einsum("ij,ij->i", n, l_vec / dist[:, None]), 0, None) * (820.0 / dist) ** 2
    val = np.where(ids >= 0, albedo * shade[np.maximum(ids, 0)] * 0.55, 0.0)
    val = val.reshape(cam.height, s, cam.width, s).mean(axis=(1, 3))
    rng = np.random.default_rng(seed)
    return np.clip(val * 255 + rng.normal(0, noise, val.shape), 0, 255).round().astype(np.uint8)


def bench_textureless(voxel: float, threshold: float | None) -> None:
    print("\n== textureless head: carving from the visual hull with the four stereo cameras")
    from samples.generator.generate import PROJECTOR_AZIMUTHS_DEG

    cams = sample_cameras()
    verts, faces, views = ground_truth()
    lights = [np.array([820 * np.sin(np.radians(a)), 0.0, 820 * np.cos(np.radians(a))]) for a in PROJECTOR_AZIMUTHS_DEG]
    pins, imgs = [], []
    for i, name in enumerate(("1A", "1B", "2A", "2B")):
        c = cams[name]
        pin = PinholeCamera(K=c.K, R=c.rotation, t=c.translation, width=c.width, height=c.height, name=name)
        pins.append(pin)
        imgs.append(lambert_render(pin, verts, faces, lights, seed=i))
    cv2.imwrite(str(REPO / "build" / "bench_volume_textureless_1A.png"), imgs[0])
    sils = [threshold_silhouette(im) for im in imgs]
    lo, hi = verts.min(axis=0) - 60, verts.max(axis=0) + 60
    with Clock() as clk:
        hull = visual_hull(pins, sils, lo, hi, HullOptions(voxel_mm=max(voxel, 1.0)))
        hv, hf = hull.mesh()
    print(f"  hull {clk}", flush=True)
    seen = views >= 2
    rec, prec = within(hv, hf, verts, faces, seen)
    row("textureless: hull alone, true surface within 1 mm", f"{rec:.1f} %", f"precision {prec:.1f} %")
    # numba's kernels are compiled and cached on the first run in a checkout; time a second run
    with Clock() as clk:
        res = space_carve(pins, imgs, hull, CarveOptions(voxel_mm=voxel, threshold=threshold), silhouettes=sils)
    cv_, cf = res.mesh()
    rec, prec = within(cv_, cf, verts, faces, seen)
    row(f"textureless: carved ({voxel} mm voxels), true surface within 1 mm", f"{rec:.1f} %",
        f"precision {prec:.1f} %; {clk}; passes {res.passes}; threshold {res.threshold * 255:.2f} DN; "
        f"{res.occupancy.size / 1e6:.0f} M voxels")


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
    for label, opts in (("README recipe (0.19, dilate 10, erode 7)", SilhouetteOptions(threshold=0.19)),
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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", default="sample,textureless,dino")
    ap.add_argument("--voxel", type=float, default=0.5, help="carving voxel size (mm)")
    ap.add_argument("--hull-voxel", type=float, default=1.0)
    ap.add_argument("--threshold", type=float, default=None, help="carving colour threshold (0..1); default from noise")
    ap.add_argument("--dino", type=Path, default=DINO)
    ap.add_argument("--kappa", type=float, nargs="+", default=[1.0, 1.5], help="carving kappa values for the dino")
    args = ap.parse_args()
    (REPO / "build").mkdir(exist_ok=True)
    import numba

    print(f"numba threads {numba.get_num_threads()}, load average {os.getloadavg()}")
    parts = args.only.split(",")
    if "sample" in parts:
        bench_sample(args.hull_voxel)
    if "textureless" in parts:
        bench_textureless(args.voxel, args.threshold)
    if "dino" in parts and args.dino.is_dir():
        for kappa in args.kappa:
            bench_dino(args.dino, args.voxel, kappa)
    print("\n| measure | value | notes |\n|---|---|---|")
    for r in ROWS:
        print(f"| {r[0]} | {r[1]} | {r[2]} |")
    print(f"\npeak memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
