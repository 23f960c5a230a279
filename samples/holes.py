"""Hole-filling and smoothing scenarios with known answers, shared by tests/test_holes*.py,
tests/test_smoothing.py and benchmarks/bench_holes.py: the sample's ground-truth head cropped to an
open face scan with round holes punched in it, a noisy icosphere, a large scan with many holes."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from blender_addon.geometry import punch_holes, shapes, topology
from colmap_bridge.evaluate.distance import MeshDistance, sample_surface
from colmap_bridge.meshio import read_mesh

REPO = Path(__file__).resolve().parents[1]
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
