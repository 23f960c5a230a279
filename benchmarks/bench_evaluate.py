"""Exact point-to-mesh distance at the size issue 17 names: 500k points against a 200k-triangle mesh.

    .venv/bin/python benchmarks/bench_evaluate.py [--points 500000] [--triangles 200000] [--check 200] [--score-points 440000]

The mesh is a bumpy closed surface about a head's size (radius 100 mm); 96 % of the points lie within
a few tenths of a millimetre of it (as a reconstruction's do), 4 % are strays up to half a metre away.
Prints the tree build and query times (wall, CPU, load average: the machine is shared), the rate,
and the largest difference from brute force (every point against every triangle) on a subset.
Then the report's ground-truth scoring at the demo frame's size (``score_points`` as ``report`` calls
it: a 440k-point cloud against a 130k-triangle surface of the frame's seen area (64,000 mm^2) sampled every 0.1 mm,
whose nearest cloud points are found exactly), with its parts' times.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from clock import Clock, load  # noqa: E402
from colmap_bridge.evaluate import score_points  # noqa: E402
from colmap_bridge.evaluate.distance import MeshDistance, brute_force_distance, sample_surface, surface_order  # noqa: E402
from colmap_bridge.evaluate.nearest import NearestPoints  # noqa: E402


def bumpy_sphere(triangles: int, radius: float = 100.0):
    """A UV sphere with ``triangles`` faces (about), its radius modulated by a few low harmonics."""
    n_lat = max(int(np.sqrt(triangles / 4)), 3)
    n_lon = max(int(triangles / (2 * n_lat)), 3)
    lat = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    r = radius * (1 + 0.08 * np.sin(3 * la) * np.cos(5 * lo) + 0.03 * np.cos(11 * lo))
    v = np.stack([r * np.sin(la) * np.cos(lo), r * np.sin(la) * np.sin(lo), r * np.cos(la)], -1).reshape(-1, 3)
    v = np.vstack([[0, 0, radius], v, [0, 0, -radius]])
    ring = np.arange(n_lat - 1)[:, None] * n_lon + np.arange(n_lon)[None] + 1
    nxt = np.roll(ring, -1, axis=1)
    quads = [np.stack([ring[:-1], ring[1:], nxt[1:]], -1), np.stack([ring[:-1], nxt[1:], nxt[:-1]], -1)]
    caps = [np.stack([np.zeros(n_lon, int), ring[0], nxt[0]], -1),
            np.stack([np.full(n_lon, len(v) - 1), nxt[-1], ring[-1]], -1)]
    return v, np.vstack([q.reshape(-1, 3) for q in quads] + caps)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=500_000)
    ap.add_argument("--triangles", type=int, default=200_000)
    ap.add_argument("--check", type=int, default=200, help="points checked against brute force")
    ap.add_argument("--score-points", type=int, default=440_000, help="cloud size for the report's scoring (0: skip)")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    v, f = bumpy_sphere(args.triangles)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum()
    near = int(0.96 * args.points)
    surface, _ = sample_surface(v, f, np.sqrt(area / near), seed=1)
    surface = surface[:near] + rng.normal(0, 0.3, (min(near, len(surface)), 3))
    strays = rng.uniform(-500, 500, (args.points - len(surface), 3))
    points = np.vstack([surface, strays])
    print(f"== {len(points)} points ({len(strays)} strays) against {len(f)} triangles; {load()}")

    with Clock() as warm:  # numba's compiled code comes from its cache after the first run ever
        MeshDistance(v[:10], np.array([[0, 1, 2]])).query(points[:10])
    print(f"  first call (load compiled kernels) {warm}")
    with Clock() as build:
        md = MeshDistance(v, f)
    with Clock() as query:
        d = md.query(points)
    total = build.wall + query.wall
    print(f"  build {build}\n  query {query}")
    print(f"  build + query {total:.2f} s wall ({len(points) / query.wall / 1e6:.2f} M points/s), "
          f"target <= 5 s: {'met' if total <= 5 else 'MISSED'}")
    print(f"  distances: median {np.median(d[:near]):.3f} mm near the surface, strays up to {d[near:].max():.0f} mm")

    pick = np.concatenate([rng.choice(near, args.check - args.check // 4, replace=False),
                           near + rng.choice(len(strays), args.check // 4, replace=False)])
    with Clock() as brute:
        ref = brute_force_distance(points[pick], v, f, chunk=max(1, 2_000_000 // len(f)))
    err = np.abs(d[pick] - ref)
    print(f"  brute force on {len(pick)} points ({brute}): largest difference {err.max():.2e} mm, "
          f"relative {np.max(err / np.maximum(ref, 1e-12)):.2e}")
    if err.max() > 1e-9 * max(1.0, ref.max()):
        raise SystemExit("MeshDistance differs from brute force")
    if args.score_points:
        report_scoring(args.score_points, rng)


def report_scoring(n_points: int, rng) -> None:
    """What ``report`` does with ground truth for one cloud, at the demo frame's size."""
    v, f = bumpy_sphere(130_000, radius=68.0)  # the frame's seen ground truth: about 64,000 mm^2
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum()
    cloud, _ = sample_surface(v, f, np.sqrt(area / n_points), seed=2)
    cloud = cloud[:n_points] + rng.normal(0, 0.05, (min(n_points, len(cloud)), 3))
    print(f"== report scoring: {len(cloud)} cloud points against {len(f)} triangles, ground truth every 0.1 mm; "
          f"{load()}")
    with Clock() as total:
        with Clock() as build:
            truth = MeshDistance(v, f)
        with Clock() as to_truth:
            truth.query(cloud)
        with Clock() as sampling:
            samples, on = sample_surface(v, f, 0.1)
            order = surface_order(v, f, on)
        with Clock() as nearest:
            d, _ = NearestPoints(cloud).query(samples, order=order)
    print(f"  {len(samples)} ground-truth samples; truth tree {build}; cloud -> truth {to_truth}; "
          f"sampling {sampling}; samples -> nearest cloud point {nearest}")
    print(f"  parts together {total}")
    with Clock() as scoring:
        s = score_points(cloud, v, f, tolerance_mm=0.5, distance=truth)
    print(f"  score_points with the tree built: {scoring}; precision {s.precision_pct:.2f} %, recall {s.recall_pct:.2f} %")
    pick = rng.choice(len(samples), 20_000, replace=False)
    from scipy.spatial import cKDTree

    if not np.array_equal(d[pick], cKDTree(cloud).query(samples[pick])[0]):
        raise SystemExit("NearestPoints differs from scipy's k-d tree")
    print("  nearest distances identical to scipy's k-d tree on 20000 samples")


if __name__ == "__main__":
    main()
