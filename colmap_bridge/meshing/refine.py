"""Poisson surface -> the fused points' surface (the refinement after trimming).

Poisson at the depth the frame can afford (cells of 5-7 point spacings) smooths what is smaller
than a cell (nostrils, lips, brow) and its flat triangles cut chords through curved skin. Here the
mesh is first split until its edges are a few point spacings long, then each vertex moves along
its normal onto a weighted quadratic fit of the fused points around it (moving least squares in
the vertex's own frame: a second-order fit has no curvature bias, unlike a plane or a centroid).
A vertex moves only where the points support it: enough of them within one Poisson cell, facing
the same way (so the other side of a lip or a nostril's wall does not pull), inside the fit's
footprint (at the border the fit drops to a tilted plane), and by at most half a cell (Poisson
places its surface within a cell; more is another surface). Points far off the fit (by the
points' own spread) are down-weighted in a second round.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .topology import subdivide_midpoints


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # area-weighted
    vn = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(vn, faces[:, k], fn)
    length = np.linalg.norm(vn, axis=1, keepdims=True)
    return np.divide(vn, length, out=np.zeros_like(vn), where=length > 0)


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    tri = vertices[faces]
    return np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])


def subdivision_levels(vertices: np.ndarray, faces: np.ndarray, spacing_mm: float, max_edge_spacings: float,
                       max_levels: int) -> int:
    """How many midpoint splits bring the median edge to at most ``max_edge_spacings`` point spacings."""
    if max_levels <= 0 or len(faces) == 0:
        return 0
    e = np.linalg.norm(vertices[faces[:, 1]] - vertices[faces[:, 0]], axis=1)
    ratio = float(np.median(e)) / (max_edge_spacings * spacing_mm)
    return int(np.clip(np.ceil(np.log2(max(ratio, 1.0))), 0, max_levels))


def _tangent_frames(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.where(np.abs(n[:, [0]]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(n, t1)


def _weighted_fit(A: np.ndarray, h: np.ndarray, w: np.ndarray, ridge: np.ndarray) -> np.ndarray:
    """Per vertex: argmin sum w (A x - h)^2 + ridge * |x|^2 (ridge per column); (V, C)."""
    AtW = A.transpose(0, 2, 1) * w[:, None, :]
    M = AtW @ A + ridge[:, :, None] * np.eye(A.shape[2])[None] * w.sum(axis=1)[:, None, None]
    b = (AtW @ h[..., None])[..., 0]
    M[:, np.arange(A.shape[2]), np.arange(A.shape[2])] += 1e-12
    return np.linalg.solve(M, b[..., None])[..., 0]


def surface_offsets(vertices: np.ndarray, normals: np.ndarray, points: np.ndarray, point_normals: np.ndarray,
                    tree: cKDTree, *, radius_mm: float, neighbours: int, min_points: int,
                    max_normal_angle_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(V,) signed distance along each vertex normal to the points' local surface, (V,) bool supported."""
    d, idx = tree.query(vertices, k=neighbours, distance_upper_bound=radius_mm, workers=-1)
    valid = np.isfinite(d)
    idx = np.where(valid, idx, 0)
    rel = points[idx] - vertices[:, None, :]
    h = np.einsum("vkc,vc->vk", rel, normals)
    t1, t2 = _tangent_frames(normals)
    u, w = np.einsum("vkc,vc->vk", rel, t1), np.einsum("vkc,vc->vk", rel, t2)
    valid &= np.einsum("vkc,vc->vk", point_normals[idx], normals) > np.cos(np.radians(max_normal_angle_deg))
    count = valid.sum(axis=1)
    r2 = u * u + w * w
    # the neighbourhood's own size scales the weights and the coordinates (conditioning)
    scale = np.sqrt(np.sum(np.where(valid, r2, 0), axis=1) / np.maximum(count, 1))
    scale = np.maximum(scale, 1e-9)[:, None]
    U, W = u / scale, w / scale
    weight = np.where(valid, np.exp(-(U * U + W * W)), 0.0)
    A = np.stack([np.ones_like(U), U, W, U * U, U * W, W * W], axis=2)
    # a vertex off its points' footprint (a border) would extrapolate a quadratic: fit a plane there
    centre = np.hypot((weight * U).sum(1), (weight * W).sum(1)) / np.maximum(weight.sum(1), 1e-12)
    one_sided = centre > 0.5
    ridge = np.zeros((len(vertices), 6))
    ridge[:, 0:3] = 1e-6
    ridge[:, 3:] = np.where(one_sided, 1e6, 1e-3)[:, None]
    offset = np.zeros(len(vertices))
    supported = count >= min_points
    sel = np.nonzero(supported)[0]
    if len(sel) == 0:
        return offset, supported
    A, hs, ws, rs = A[sel], h[sel], weight[sel], ridge[sel]
    x = _weighted_fit(A, hs, ws, rs)
    # second round: points farther off the fit than 3 robust spreads (MAD) are the other surface or outliers
    res = hs - np.einsum("vkc,vc->vk", A, x)
    good = ws > 0
    mad = np.nanmedian(np.where(good, np.abs(res), np.nan), axis=1)  # every row has min_points >= 1 points
    cut = 3.0 * 1.4826 * np.maximum(mad, 1e-6)
    ws = ws * (np.abs(res) <= cut[:, None])
    keep = (ws > 0).sum(axis=1) >= min_points
    x2 = _weighted_fit(A, hs, ws, rs)
    offset[sel] = np.where(keep, x2[:, 0], x[:, 0])
    return offset, supported


def refine_to_points(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, point_normals: np.ndarray,
                     tree: cKDTree, *, cell_mm: float, spacing_mm: float, options) -> tuple[np.ndarray, np.ndarray, dict]:
    """Subdivided and point-fitted (vertices, faces) with statistics. ``options``: MeshingOptions."""
    levels = subdivision_levels(vertices, faces, spacing_mm, options.refine_edge_spacings, options.refine_max_subdivisions)
    for _ in range(levels):
        vertices, faces = subdivide_midpoints(vertices, faces)
    max_shift = 0.5 * cell_mm
    moved = np.zeros(len(vertices), dtype=bool)
    shifts = []
    for _ in range(options.refine_iterations):
        normals = vertex_normals(vertices, faces)
        offset, supported = surface_offsets(vertices, normals, points, point_normals, tree,
                                            radius_mm=options.refine_radius_cells * cell_mm,
                                            neighbours=options.refine_neighbours, min_points=options.refine_min_points,
                                            max_normal_angle_deg=options.refine_max_normal_angle_deg)
        ok = supported & (np.abs(offset) <= max_shift)
        new = vertices + np.where(ok, offset, 0.0)[:, None] * normals
        # a triangle the move turns over (a crease folding) keeps its corners where they were
        before, after = face_normals(vertices, faces), face_normals(new, faces)
        flipped = np.einsum("ij,ij->i", before, after) <= 0
        if flipped.any():
            back = np.zeros(len(vertices), dtype=bool)
            back[faces[flipped].ravel()] = True
            new[back] = vertices[back]
            ok &= ~back
        shifts.append(float(np.mean(np.abs(offset[ok]))) if ok.any() else 0.0)
        moved |= ok
        vertices = new
    stats = {"subdivisions": levels, "vertices": len(vertices), "faces": len(faces),
             "moved_pct": 100.0 * float(moved.mean()) if len(moved) else 0.0,
             "mean_shift_mm": [round(s, 4) for s in shifts]}
    return vertices, faces, stats
