"""Exact point-to-mesh distance at the size issue 17 names: 500k points against a 200k-triangle mesh.

    .venv/bin/python benchmarks/bench_evaluate.py [--points 500000] [--triangles 200000] [--check 200]

The mesh is a bumpy closed surface about a head's size (radius 100 mm); 96 % of the points lie within
a few tenths of a millimetre of it (as a reconstruction's do), 4 % are strays up to half a metre away.
Prints the tree build and query times (wall, CPU, load average: the machine is shared), the rate,
and the largest difference from brute force (every point against every triangle) on a subset.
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
from colmap_bridge.evaluate.distance import MeshDistance, brute_force_distance, sample_surface  # noqa: E402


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


if __name__ == "__main__":
    main()
