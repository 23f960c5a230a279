"""Hole-filling and smoothing scenarios with known answers, shared by tests/test_holes*.py,
tests/test_smoothing.py and benchmarks/bench_holes.py: the sample's ground-truth head cropped to an
open face scan (its regular grid, or a Poisson mesh of the same surface) with round holes punched in
it, the true surface to score fills against, a noisy icosphere, a large scan with many holes."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from blender_addon.geometry import find_boundary_loops, punch_holes, shapes, topology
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


def poisson_face_scan(front_z: float = FRONT_Z_MM, depth: int = 8, noise_mm: float = 0.02, seed: int = 5):
    """The generator's face as a reconstruction would mesh it: oriented points on the true surface
    (with noise along the normal) through Poisson (pycolmap), marching-cubes triangles of uneven
    shape, cropped to the front like :func:`face_scan`. Cached under build/test-cache."""
    import hashlib

    from samples.generator.subjects import face

    cache = REPO / "build" / "test-cache"
    code = (REPO / "samples" / "generator" / "subjects.py").read_bytes() + f"{front_z}-{depth}-{noise_mm}-{seed}".encode()
    path = cache / f"poisson_face-{hashlib.sha256(code).hexdigest()[:12]}.npz"
    if path.is_file():
        z = np.load(path)
        return z["vertices"], z["faces"]
    import tempfile

    import pycolmap
    from colmap_bridge.meshio import read_ply, write_ply

    v, f = face(2)
    n = -topology.face_normals(v, f, unit=False)  # the generator's triangles wind inwards
    normals = np.zeros_like(v)
    for k in range(3):
        np.add.at(normals, f[:, k], n)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    keep = v[:, 2] > front_z - 15.0
    rng = np.random.default_rng(seed)
    points = v[keep] + normals[keep] * rng.normal(0.0, noise_mm, (int(keep.sum()), 1))
    options = pycolmap.PoissonMeshingOptions()
    options.depth, options.trim, options.color = depth, 0, 0
    with tempfile.TemporaryDirectory() as tmp:
        cloud, mesh = Path(tmp) / "points.ply", Path(tmp) / "mesh.ply"
        write_ply(cloud, points.astype("f4"), vertex_props={f"n{c}": normals[keep][:, i].astype("f4")
                                                            for i, c in enumerate("xyz")})
        pycolmap.poisson_meshing(str(cloud), str(mesh), options)
        ply = read_ply(mesh)
    pv = np.stack([ply["vertex"][c] for c in "xyz"], axis=1).astype(np.float64)
    pf = ply["face"]["vertex_indices"].astype(np.int64)
    pf = pf[pv[pf].mean(axis=1)[:, 2] > front_z]
    label = topology.face_components(pf, len(pv))
    pf = pf[label == np.argmax(np.bincount(label))]
    pv, pf, _ = topology.remove_unused_vertices(pv, pf)
    cache.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".tmp-{path.name}")
    with open(tmp, "wb") as fh:
        np.savez(fh, vertices=pv, faces=pf)
    tmp.replace(path)
    return pv, pf


def surface_point(vertices: np.ndarray, x: float, y: float) -> np.ndarray:
    """The frontmost scan vertex nearest to (x, y)."""
    d = (vertices[:, 0] - x) ** 2 + (vertices[:, 1] - y) ** 2 - 1e-6 * vertices[:, 2]
    return vertices[np.argmin(d)]


def punched_face_scan(scan: str = "grid"):
    """(vertices, faces, punched faces, centres (h, 3), diameters (h,)) for SITES; ``scan`` "grid" is
    the sample's true mesh (a regular grid), "poisson" :func:`poisson_face_scan`."""
    vertices, faces = face_scan() if scan == "grid" else poisson_face_scan()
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


TRUE_RESOLUTION = 4  # the generator's analytic surface, as a mesh 4x finer: chord error 16x below the scan's
RING_MM = 4.0  # the scan around a hole that its fill is compared with: this wide a band outside the hole


class TrueSurface:
    """Signed distances (mm, positive outside) to the subject's analytic surface near some points,
    standing in as the generator's face at TRUE_RESOLUTION (its triangles 4x smaller than the
    scan's). Only the triangles within ``reach`` of a centre are kept: a KD-tree over their
    centroids gives candidates, the exact closest point on each candidate decides."""

    def __init__(self, centres: np.ndarray, reach: float, resolution: int = TRUE_RESOLUTION):
        from scipy.spatial import cKDTree

        from samples.generator.subjects import face

        v, f = face(resolution)
        centroid = v[f].mean(axis=1)
        near = np.zeros(len(f), bool)
        for c in np.asarray(centres, dtype=np.float64).reshape(-1, 3):
            near |= np.einsum("ij,ij->i", centroid - c, centroid - c) < reach * reach
        self.vertices, self.faces = v, f[near]
        outward = 1.0 if shapes.signed_volume(v, f) > 0 else -1.0  # the generator winds its triangles inwards
        self.normals = outward * topology.face_normals(v, self.faces)
        self.tree = cKDTree(centroid[near])

    def signed(self, points: np.ndarray, k: int = 12) -> np.ndarray:
        from colmap_bridge.evaluate.distance import closest_on_triangles

        points = np.asarray(points, dtype=np.float64)
        _, idx = self.tree.query(points, k=k)
        tri = self.faces[idx.ravel()]
        p = np.repeat(points, k, axis=0)
        q = closest_on_triangles(p, self.vertices[tri[:, 0]], self.vertices[tri[:, 1]], self.vertices[tri[:, 2]])
        d = np.linalg.norm(p - q, axis=1).reshape(-1, k)
        best = np.argmin(d, axis=1)
        rows = np.arange(len(points))
        side = np.sign(np.einsum("ij,ij->i", points - q.reshape(-1, k, 3)[rows, best],
                                 self.normals[idx[rows, best]]))
        return d[rows, best] * np.where(side == 0, 1.0, side)


def surface_offsets(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray, k: int = 12):
    """For each point, (distance to the surface of ``faces``, distance along the normal of the
    closest triangle): the second leaves out how far a point lies beyond the surface's border,
    so it measures how far a surface was moved off, not how much of a hole it covers."""
    from scipy.spatial import cKDTree

    from colmap_bridge.evaluate.distance import closest_on_triangles

    points = np.asarray(points, dtype=np.float64)
    tree = cKDTree(vertices[faces].mean(axis=1))
    _, idx = tree.query(points, k=min(k, len(faces)))
    idx = idx.reshape(len(points), -1)
    tri = faces[idx.ravel()]
    p = np.repeat(points, idx.shape[1], axis=0)
    q = closest_on_triangles(p, vertices[tri[:, 0]], vertices[tri[:, 1]], vertices[tri[:, 2]])
    d = np.linalg.norm(p - q, axis=1).reshape(idx.shape)
    best = np.argmin(d, axis=1)
    rows = np.arange(len(points))
    normal = topology.face_normals(vertices, faces[idx[rows, best]])
    offset = np.abs(np.einsum("ij,ij->i", points - q.reshape(*idx.shape, 3)[rows, best], normal))
    return d[rows, best], offset


def fill_truth(vertices, faces, punched_faces, report, centres, diameters, truth: TrueSurface | None = None,
               spacing_mm: float = 0.1):
    """Fills against the true surface: per site, the signed distance of the fill's surface samples,
    the unsigned distance of the scan's own surface in a RING_MM band around the hole (what the
    fill should match), and every new triangle's smallest angle (deg): per site the fill's, in the
    totals also the faces the rim edits changed or cut (``fill_only_*`` leave those out). Returns
    (rows, totals)."""
    truth = truth or TrueSurface(centres, 0.5 * float(np.max(diameters)) + RING_MM + 3.0)
    new_of_site = {k: [] for k in range(len(centres))}
    for h in report.filled:
        new = faces[h.first_face:h.first_face + h.new_faces]
        k = int(np.argmin(np.linalg.norm(centres - vertices[new].mean(axis=(0, 1)), axis=1)))
        new_of_site[k].append(new)
    centroid = vertices[punched_faces].mean(axis=1)
    rows, fill_all, ring_all, angles_all = [], [], [], []
    for k, (c, dia) in enumerate(zip(centres, diameters)):
        if not new_of_site[k]:
            rows.append({"diameter": float(dia), "filled": False})
            continue
        new = np.vstack(new_of_site[k])
        fill_points, _ = sample_surface(vertices, new, spacing_mm)
        dist = np.linalg.norm(centroid - c, axis=1)
        ring = punched_faces[(dist > 0.5 * dia) & (dist < 0.5 * dia + RING_MM)]
        ring_points, _ = sample_surface(vertices, ring, spacing_mm)
        fill_d, ring_d = truth.signed(fill_points), truth.signed(ring_points)
        angles = topology.triangle_min_angles(vertices, new)
        fill_all.append(fill_d)
        ring_all.append(ring_d)
        angles_all.append(angles)
        rows.append({"diameter": float(dia), "filled": True, "new_faces": len(new),
                     "fill_signed": float(fill_d.mean()), "fill_abs": float(np.abs(fill_d).mean()),
                     "ring_abs": float(np.abs(ring_d).mean()),
                     "ratio": float(np.abs(fill_d).mean() / max(np.abs(ring_d).mean(), 1e-12)),
                     "under_20": float((angles < 20).mean()), "min_angle": float(angles.min())})
    fill_d, ring_d, angles = np.concatenate(fill_all), np.concatenate(ring_all), np.concatenate(angles_all)
    fill_only = angles
    # every face that is not an untouched input face counts as new: the fill's and those the rim
    # edits changed (merges) or cut (pieces of split faces); trimmed faces are gone, the fill covers them
    rim = report.rim
    if rim.edited and report.filled:
        edited = faces[:report.filled[0].first_face]
        source = rim.face_source()
        touched = np.isin(source, rim.changed_faces) | (np.arange(len(source)) >= len(source) - len(rim.piece_of))
        angles = np.concatenate([angles, topology.triangle_min_angles(vertices, edited[touched])])
    corner_min, forced = rim_corners(vertices, np.vstack([faces[h.first_face:h.first_face + h.new_faces]
                                                          for h in report.filled]),
                                     len(vertices) - sum(h.new_vertices for h in report.holes))
    totals = {"fill_signed": float(fill_d.mean()), "fill_abs": float(np.abs(fill_d).mean()),
              "inside": float((fill_d < 0).mean()), "ring_abs": float(np.abs(ring_d).mean()),
              "ratio": float(np.abs(fill_d).mean() / np.abs(ring_d).mean()),
              "all_ge_20": float((angles >= 20).mean()), "min_angle": float(angles.min()),
              "new_faces": int(len(angles)), "edited_faces": int(len(angles) - len(fill_only)),
              "fill_only_ge_20": float((fill_only >= 20).mean()), "fill_only_min_angle": float(fill_only.min()),
              "rim_corner_min": corner_min, "forced_under_20": forced}
    return rows, totals


def rim_corners(vertices, new_faces, n_original: int, limit_deg: float = 20.0):
    """What the rims allow: the smallest corner a hole's rim makes towards its fill (the fill's
    angles at each original vertex summed, degrees) and how many new triangles sit in a rim corner
    narrower than ``limit_deg``. A triangle in such a corner has an angle no larger than the corner,
    so while the rim is kept as it is, that many new triangles miss the limit whatever the fill."""
    angle = topology.corner_angles(vertices, new_faces)
    corner = np.bincount(new_faces.ravel(), weights=angle.ravel(), minlength=len(vertices))
    rim = np.unique(new_faces[new_faces < n_original])
    narrow = np.zeros(len(vertices), bool)
    narrow[rim[corner[rim] < limit_deg]] = True
    return float(corner[rim].min()), int(narrow[new_faces].any(axis=1).sum())


def rim_scan():
    """A curved grid with a 6 mm square hole whose rim has a straight edge 2.25 mm long (the strip of
    faces along it rebuilt by hand around one face over the edge, its middle rim vertex left
    unused) and, across the hole, a rim edge 0.02 mm long (a rim face split by hand at 2 % of
    its edge): (vertices, faces, the tiny edge's extra vertex)."""
    v, f = shapes.grid(25, 25)
    centroid = v[f].mean(axis=1)
    f = f[~((np.abs(centroid[:, 0] - 12) < 3) & (np.abs(centroid[:, 1] - 12) < 3))]
    v[:, 2] = 0.02 * (v[:, 0] - 12) ** 2
    loop = min(find_boundary_loops(f, len(v)), key=len)
    L = len(loop)
    step = np.roll(v[loop], -1, axis=0) - v[loop]
    i = next(i for i in range(L)
             if np.allclose(step[(i + 1) % L], step[i]) and np.isclose(np.linalg.norm(step[i]), 1.0))
    p = [int(loop[(i + k) % L]) for k in range(3)]
    # the row behind the run, away from the hole's centre
    perp = np.array([-step[i, 1], step[i, 0], 0.0])
    if np.dot(perp[:2], v[p[1], :2] - 12.0) < 0:
        perp = -perp
    q = [int(np.argmin(np.linalg.norm(v[:, :2] - (v[k, :2] + perp[:2]), axis=1))) for k in p]
    v[p[2], :2] += 0.25 * step[i, :2]  # 2.25 mm: longer than 1.5x the rim's edges around it
    v[p[2], 2] = 0.02 * (v[p[2], 0] - 12) ** 2
    strip = np.isin(f, p + q).all(axis=1)
    normal = topology.face_normals(v, f[strip], unit=False).sum(axis=0)
    rebuilt = np.array([[p[0], p[2], q[1]], [p[0], q[1], q[0]], [p[2], q[2], q[1]]])
    flip = topology.face_normals(v, rebuilt) @ normal < 0
    rebuilt[flip] = rebuilt[flip][:, ::-1]
    f = np.vstack([f[~strip], rebuilt])
    loop = min(find_boundary_loops(f, len(v)), key=len)
    p, q = loop[len(loop) // 2], loop[len(loop) // 2 + 1]
    k = np.flatnonzero(((f == p) | (f == q)).sum(axis=1) == 2)[0]
    a, b, c = np.roll(f[k], -list(f[k]).index(p) if f[k][(list(f[k]).index(p) + 1) % 3] == q else -list(f[k]).index(q))
    s = len(v)
    v = np.vstack([v, v[a] + 0.02 * (v[b] - v[a])])
    f = np.vstack([np.delete(f, k, axis=0), [a, s, c], [s, b, c]])
    return v, f, s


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
