"""Hole filling, cleanup and smoothing (issue 8): the numbers, printed.

    .venv/bin/python benchmarks/bench_holes.py [--skip-large]

1. The sample's ground-truth head, cropped to its front (an open face scan with one outer
   border), with round holes punched 2-15 mm across: per hole size the mean distance of the
   filled surface to the original surface, the share of new triangles whose smallest angle is at
   least 20 degrees, and new edge lengths relative to the hole boundary's mean edge.
2. Taubin smoothing of a noisy icosphere: noise reduction and volume change.
3. A 200k-triangle face scan with 50 holes: time to find and fill them all.
The scenario functions here are shared with tests/test_holes*.py.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from blender_addon.geometry import (HoleOptions, clean_mesh, fill_holes, find_boundary_loops,  # noqa: E402
                                    punch_holes, shapes, smooth, topology)
from colmap_bridge.evaluate.distance import MeshDistance, sample_surface  # noqa: E402
from colmap_bridge.meshio import read_mesh  # noqa: E402

SAMPLE = REPO / "samples" / "face_rig"
FRONT_Z_MM = 20.0  # the crop that turns the closed ground-truth head into an open face scan

# (x, y) on the face (mm, world: y up, face towards +z) and hole diameters, mm; sites are far
# apart and at least 15 mm inside the crop border
SITES = [((45, 10), 2.0), ((-45, 10), 3.0), ((30, 60), 4.0), ((-30, 60), 5.0), ((0, 80), 6.0),
         ((50, -30), 8.0), ((-50, -30), 8.0), ((0, 30), 10.0), ((-20, -70), 10.0), ((0, -10), 10.0),
         ((60, 40), 12.0), ((20, -70), 15.0)]


def face_scan(resolution: int = 1, front_z: float = FRONT_Z_MM):
    """The ground-truth head's front as an open surface: (vertices (n, 3) mm, faces (m, 3))."""
    if resolution == 1:
        from samples.generator.ground_truth import ensure_ground_truth

        gt = ensure_ground_truth(SAMPLE)
        vertices, faces = read_mesh(gt / "ground_truth" / "frame_000" / "mesh.ply")
    else:
        from samples.generator.subjects import face

        vertices, faces = face(resolution)
    faces = faces[vertices[faces].mean(axis=1)[:, 2] > front_z]
    vertices, faces, _ = topology.remove_unused_vertices(vertices, faces)
    return vertices, faces


def surface_point(vertices: np.ndarray, x: float, y: float) -> np.ndarray:
    """The frontmost scan vertex nearest to (x, y)."""
    d = (vertices[:, 0] - x) ** 2 + (vertices[:, 1] - y) ** 2 - 1e-6 * vertices[:, 2]
    return vertices[np.argmin(d)]


def punched_face_scan():
    """(vertices, faces, punched faces, centres (h, 3), diameters (h,)) for SITES."""
    vertices, faces = face_scan()
    centres = np.array([surface_point(vertices, x, y) for (x, y), _ in SITES])
    diameters = np.array([d for _, d in SITES])
    return vertices, faces, punch_holes(vertices, faces, centres, diameters), centres, diameters


def hole_metrics(original_vertices, original_faces, punched_faces, vertices, faces, report, centres, diameters,
                 distance: MeshDistance | None = None, spacing_mm: float = 0.1):
    """Per punched site: mean / max distance of the new surface to the original, share of new
    triangles with smallest angle >= 20 deg, new edge lengths over the boundary mean edge."""
    distance = distance or MeshDistance(original_vertices, original_faces)
    old_edges = topology.unique_edges(punched_faces)
    old_keys = topology.edge_keys(old_edges[:, 0], old_edges[:, 1], len(vertices))
    site_faces = {k: [] for k in range(len(centres))}
    site_boundary = {k: [] for k in range(len(centres))}
    for h in report.filled:
        new = faces[h.first_face:h.first_face + h.new_faces]
        k = int(np.argmin(np.linalg.norm(centres - vertices[new].mean(axis=(0, 1)), axis=1)))
        site_faces[k].append(new)
        site_boundary[k].append(h.stats.mean_edge_length)
    rows = []
    for k in range(len(centres)):
        if not site_faces[k]:
            rows.append({"diameter": float(diameters[k]), "filled": False})
            continue
        new = np.vstack(site_faces[k])
        points, _ = sample_surface(vertices, new, spacing_mm)
        d = distance.query(np.vstack([points, vertices[np.unique(new)]]))
        angles = topology.triangle_min_angles(vertices, new)
        e = topology.unique_edges(new)
        fresh = ~np.isin(topology.edge_keys(e[:, 0], e[:, 1], len(vertices)), old_keys)
        ratio = np.linalg.norm(vertices[e[fresh, 0]] - vertices[e[fresh, 1]], axis=1) / np.mean(site_boundary[k])
        rows.append({"diameter": float(diameters[k]), "filled": True, "holes": len(site_faces[k]),
                     "new_faces": len(new), "mean_distance": float(d.mean()), "max_distance": float(d.max()),
                     "min_angle_ge_20": float((angles >= 20).mean()), "angles": angles, "ratios": ratio,
                     "ratio_min": float(ratio.min()) if len(ratio) else 1.0,
                     "ratio_max": float(ratio.max()) if len(ratio) else 1.0})
    return rows


def noisy_sphere(radius: float = 50.0, noise_mm: float = 0.5, subdivisions: int = 4, seed: int = 1):
    """(clean vertices, noisy vertices, faces): an icosphere with Gaussian noise along its normals."""
    vertices, faces = shapes.icosphere(subdivisions, radius)
    rng = np.random.default_rng(seed)
    noisy = vertices * (1 + rng.normal(0.0, noise_mm / radius, len(vertices)))[:, None]
    return vertices, noisy, faces


def sphere_rms(vertices: np.ndarray, radius: float) -> float:
    return float(np.sqrt(np.mean((np.linalg.norm(vertices, axis=1) - radius) ** 2)))


def large_scan_with_holes(target_faces: int = 200_000, holes: int = 50, seed: int = 3):
    """A face scan of at least target_faces triangles (after punching) with `holes` holes 3-15 mm:
    the frontmost faces of the ground-truth head generator at twice the sample's resolution."""
    full_vertices, full_faces = face_scan(resolution=2, front_z=-1e9)
    order = np.argsort(-full_vertices[full_faces].mean(axis=1)[:, 2])
    rng = np.random.default_rng(seed)
    front = full_vertices[np.unique(full_faces[order[:target_faces // 2]])]  # centres well inside the border
    centres, diameters = [], []
    while len(centres) < holes:
        p, d = front[rng.integers(len(front))], rng.uniform(3.0, 15.0)
        if all(np.linalg.norm(p - q) > (d + e) / 2 + 3 for q, e in zip(centres, diameters)):
            centres.append(p)
            diameters.append(d)
    keep = target_faces
    while True:  # grow the crop until the punched scan still has target_faces triangles
        vertices, faces, _ = topology.remove_unused_vertices(full_vertices, full_faces[order[:keep]])
        punched = punch_holes(vertices, faces, np.array(centres), np.array(diameters))
        if len(punched) >= target_faces:
            return vertices, punched
        keep += target_faces - len(punched)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-large", action="store_true", help="skip the 200k-triangle timing")
    args = parser.parse_args()

    print("1. ground-truth face scan with punched holes")
    v0, f0, punched, centres, diameters = punched_face_scan()
    t = time.perf_counter()
    v, f, report = fill_holes(v0, punched)
    elapsed = time.perf_counter() - t
    loops_left = find_boundary_loops(f, len(v))
    print(f"   scan: {len(v0)} vertices, {len(f0)} triangles; {report.summary().splitlines()[0]}")
    print(f"   boundary loops after filling: {len(loops_left)} (outer border); fill time {elapsed:.2f} s")
    rows = hole_metrics(v0, f0, punched, v, f, report, centres, diameters)
    print("   diameter  new tris  mean dist  max dist  minangle>=20  edge/boundary")
    for r in rows:
        if not r["filled"]:
            print(f"   {r['diameter']:5.1f} mm   NOT FILLED")
            continue
        print(f"   {r['diameter']:5.1f} mm  {r['new_faces']:8d}  {r['mean_distance']:7.4f} mm {r['max_distance']:6.3f} mm"
              f"  {100 * r['min_angle_ge_20']:10.1f} %  {r['ratio_min']:.2f}-{r['ratio_max']:.2f}")
    filled = [r for r in rows if r["filled"]]
    angles = np.concatenate([r["angles"] for r in filled])
    ratios = np.concatenate([r["ratios"] for r in filled])
    worst = max(r["mean_distance"] for r in filled if r["diameter"] <= 10)
    print(f"   all new triangles: {100 * (angles >= 20).mean():.1f} % with smallest angle >= 20 deg; "
          f"edge ratio {ratios.min():.2f}-{ratios.max():.2f}; worst mean distance (<= 10 mm holes) {worst:.4f} mm")

    print("2. Taubin smoothing of a noisy icosphere (radius 50 mm, noise 0.5 mm along normals)")
    clean, noisy, faces = noisy_sphere()
    v_clean = shapes.signed_volume(clean, faces)
    for label, kwargs in [("taubin x10", dict(method="taubin", iterations=10)), ("preset 0", dict(preset=0)),
                          ("preset 2", dict(preset=2)), ("laplacian x10", dict(method="laplacian", iterations=10))]:
        out, _ = smooth(noisy, faces, **kwargs)
        reduction = 1 - sphere_rms(out, 50.0) / sphere_rms(noisy, 50.0)
        volume = shapes.signed_volume(out, faces) / shapes.signed_volume(noisy, faces) - 1
        print(f"   {label:14s} noise RMS {sphere_rms(noisy, 50.0):.3f} -> {sphere_rms(out, 50.0):.3f} mm "
              f"(reduction {100 * reduction:.1f} %), volume change {100 * volume:+.3f} % "
              f"(vs clean {100 * (shapes.signed_volume(out, faces) / v_clean - 1):+.3f} %)")

    if args.skip_large:
        return
    print("3. large scan with 50 holes (timings measured on a shared, loaded 2-core machine)")
    v, f = large_scan_with_holes()
    for label, fn in [("clean_mesh", lambda: clean_mesh(v, f)), ("fill_holes", lambda: fill_holes(v, f)),
                      ("smooth preset 0", lambda: smooth(v, f, preset=0))]:
        times = []
        for _ in range(3):
            t = time.perf_counter()
            result = fn()
            times.append(time.perf_counter() - t)
        extra = ""
        if label == "fill_holes":
            _, f2, rep = result
            extra = (f"; {rep.holes_found} holes found, {len(rep.filled)} filled, "
                     f"loops left {len(find_boundary_loops(f2))}")
        print(f"   {label:16s} {len(f)} triangles: best {min(times):.2f} s, runs "
              + ", ".join(f"{x:.2f}" for x in times) + extra)


if __name__ == "__main__":
    main()
