"""Whole ``reconstruct`` on the sample capture: per-stage seconds, and quality against ground truth.

    .venv/bin/python benchmarks/bench_reconstruct.py [--max-image-size -1] [--no-compare]

Prints: per-stage wall and CPU times (with the load average: the machine is shared) of one full-resolution frame (after a small warm-up run so numba's
compiled kernels are cached, as in any run after the first), the rerun time (every stage
unchanged), the mesh's accuracy and completeness and the fused cloud's F1 over ground truth two
stereo cameras see, F1 of the fused cloud from PatchMatch only, seed-and-grow only and both,
and what fusion keeps of the surface only one vertical pair sees at min_num_pixels 2 and 5.
Without the seed-and-grow matcher installed, its maps are a STAND-IN (ground truth + noise,
holes and outliers; samples/standin.py) and the comparison says so.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from clock import Clock, load  # noqa: E402

from colmap_bridge import load_capture  # noqa: E402
from colmap_bridge.evaluate import sample_surface, score_mesh, score_points  # noqa: E402
from colmap_bridge.evaluate.raster import visible_faces  # noqa: E402
from colmap_bridge.fusion import FusionOptions, fuse_and_clean, read_fused  # noqa: E402
from colmap_bridge.meshio import read_mesh, read_ply  # noqa: E402
from colmap_bridge.pipeline import ReconstructOptions, reconstruct  # noqa: E402
from colmap_bridge.mvs.registry import MATCHER_NAMES  # noqa: E402
from colmap_bridge.validation import size_or_none  # noqa: E402
from samples.generator.ground_truth import ensure_ground_truth  # noqa: E402

SAMPLE = REPO / "samples" / "face_rig"


def load_gt():
    gt = read_ply(ensure_ground_truth(SAMPLE) / "ground_truth" / "frame_000" / "mesh.ply")
    gv = np.stack([gt["vertex"][k] for k in "xyz"], axis=1).astype(np.float64)
    gf = gt["face"]["vertex_indices"].astype(np.int64)
    return gv, gf, gt["face"]["stereo_views"]


def single_pair_faces(gv, gf, views) -> np.ndarray:
    """Faces two stereo cameras see, both of one vertical pair (the sides of the face)."""
    rig = load_capture(SAMPLE).rig
    seen = {c.name: visible_faces(c, gv, gf) for c in rig.stereo_cameras}
    out = np.zeros(len(gf), bool)
    for p in rig.pairs:
        out |= (views == 2) & seen[p.reference] & seen[p.source]
    return out


def recall_on(points, gv, gf, faces_mask, tol=0.5) -> float:
    from scipy.spatial import cKDTree

    samples, _ = sample_surface(gv, gf[faces_mask], tol / 5, seed=0)
    d, _ = cKDTree(points).query(samples)
    return 100 * float(np.mean(d <= tol))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-image-size", type=int, default=-1)
    ap.add_argument("--no-compare", action="store_true", help="only the timed run and its scores")
    args = ap.parse_args()
    import numba

    print(f"numba threads {numba.get_num_threads()}, {load()} before (other jobs share this machine)")
    gv, gf, views = load_gt()
    visible = views >= 2
    matchers = MATCHER_NAMES
    max_image_size = size_or_none(args.max_image_size)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        reconstruct(SAMPLE, tmp / "warm", ReconstructOptions(max_image_size=200, gt=None))
        options = ReconstructOptions(max_image_size=max_image_size, gt=None)
        with Clock() as clock:
            result = reconstruct(SAMPLE, tmp / "out", options)
        frame = result.frames[0]
        timings = json.loads((frame.folder / "timings.json").read_text())["stages"]
        size = "full resolution" if max_image_size is None else f"max_image_size {max_image_size}"
        print(f"\n== reconstruct, one frame, {size}, matchers {', '.join(matchers)}: {clock}")
        for name, t in timings.items():
            print(f"  {name:<11} {t['seconds']:6.1f} s wall {t.get('cpu_s', float('nan')):6.1f} s CPU")
        print(f"  {load()} after")
        with Clock() as clock:
            rerun = reconstruct(SAMPLE, tmp / "out", options)
        ran = [n for n, t in rerun.frames[0].timings["stages"].items() if t["ran"]]
        print(f"  rerun: {clock}, stages run: {ran or 'none'}")

        mv, mf = read_mesh(frame.mesh)
        fused = read_fused(frame.fused)
        with Clock() as clock:
            m1 = score_mesh(mv, mf, gv, gf, tolerance_mm=1.0, gt_visible_faces=visible)
            f05 = score_points(fused.xyz, gv, gf, tolerance_mm=0.5, gt_visible_faces=visible)
        mesh_stats = (json.loads((frame.folder / "report.json").read_text())["mesh"])
        print(f"\n== quality over ground truth seen by >= 2 stereo cameras (scoring mesh and cloud: {clock})")
        print(f"  mesh: accuracy {m1.accuracy_mm:.4f} mm (mean), 90 % within {m1.accuracy90_mm:.4f} mm; completeness "
              f"{m1.recall_pct:.2f} % within 1 mm; {len(mf)} faces, Poisson depth "
              f"{mesh_stats['poisson_depth']} ({mesh_stats['poisson_cell_mm']:.2f} mm cells), manifold "
              f"{mesh_stats['topology']['manifold']}, {mesh_stats['topology']['parts']} part(s)")
        print(f"  fused cloud ({len(fused)} points): F1 {f05.f1_pct:.2f} % at 0.5 mm (precision {f05.precision_pct:.2f}, "
              f"recall {f05.recall_pct:.2f}), accuracy {f05.accuracy_mm:.4f} mm")
        if args.no_compare:
            return
        compare(frame.workspace, gv, gf, views, max_image_size, matchers)


def compare(ws: Path, gv, gf, views, max_image_size: int | None, matchers) -> None:
    from samples.standin import StandIn, mesh_truth, write_standin_maps

    visible = views >= 2
    label = "seedgrow"
    if "seedgrow" not in matchers:
        write_standin_maps(ws, mesh_truth(gv, gf), StandIn())
        label = "seedgrow STAND-IN (ground truth + 0.06 mm noise, holes, outliers: NOT the matcher)"
    one_pair = single_pair_faces(gv, gf, views)
    print(f"\n== fused cloud by source (F1 at 0.5 mm, ground truth seen by >= 2 stereo cameras); {label}")
    base = FusionOptions(max_image_size=max_image_size)
    for combo in (("patchmatch",), ("seedgrow",), ("patchmatch", "seedgrow")):
        for mnp in ((2, 5) if combo == ("patchmatch",) else (2,)):  # 5: COLMAP's default
            with Clock() as clock:
                cloud, stats = fuse_and_clean(ws, combo, replace(base, min_num_pixels=mnp))
            if len(cloud) == 0:
                print(f"  {'+'.join(combo):<20} min_num_pixels {mnp}: no points")
                continue
            s = score_points(cloud.xyz, gv, gf, tolerance_mm=0.5, gt_visible_faces=visible)
            print(f"  {'+'.join(combo):<20} min_num_pixels {mnp}: F1 {s.f1_pct:6.2f} % (precision {s.precision_pct:6.2f}, "
                  f"recall {s.recall_pct:6.2f}), accuracy {s.accuracy_mm:.4f} mm, {len(cloud)} points, "
                  f"single-pair surface kept {recall_on(cloud.xyz, gv, gf, one_pair):6.2f} % (fusion {clock})")
            if len(combo) == 2:
                mesh_of(cloud, ws, gv, gf, visible)


def mesh_of(cloud, ws: Path, gv, gf, visible) -> None:
    """Mesh a fused cloud as the pipeline does and score it."""
    from colmap_bridge.fusion import write_fused
    from colmap_bridge.meshing import mesh_cloud
    from colmap_bridge.workspace import DenseWorkspace

    stereo = DenseWorkspace(ws).stereo_views()
    with tempfile.TemporaryDirectory() as tmp:
        write_fused(Path(tmp) / "fused.ply", cloud)
        stats = mesh_cloud(Path(tmp) / "fused.ply", Path(tmp) / "mesh.ply", stereo)
        mv, mf = read_mesh(Path(tmp) / "mesh.ply")
    m = score_mesh(mv, mf, gv, gf, tolerance_mm=1.0, gt_visible_faces=visible)
    print(f"    its mesh: accuracy {m.accuracy_mm:.4f} mm, completeness {m.recall_pct:.2f} % within 1 mm, {len(mf)} faces, "
          f"manifold {stats['topology']['manifold']}")


if __name__ == "__main__":
    main()
