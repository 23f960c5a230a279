"""Refinement of hole patches (Liepa 2003): split triangles until the vertex density inside
matches the boundary's, swapping edges to keep the triangulation Delaunay-like.

All patches of a mesh are refined together: the arrays hold every patch at once (they share
no interior edges), so each pass is a handful of numpy operations whatever the hole count.
"""
from __future__ import annotations

import numpy as np

from . import topology

DENSITY = np.sqrt(2.0)  # Liepa's density factor alpha


def _interior_edges(faces: np.ndarray, n: int):
    """Edges shared by exactly two consistently oriented faces: (h1, h2) half-edge pairs, keys of all edges."""
    a, b = topology.half_edges(faces)
    keys = topology.edge_keys(a, b, n)
    order = np.argsort(keys, kind="stable")
    sk = keys[order]
    same_next = np.r_[sk[1:] == sk[:-1], False]
    same_prev = np.r_[False, sk[1:] == sk[:-1]]
    # a pair starts at j when j and j+1 match and neither j-1 nor j+2 does
    after_pair = np.r_[same_next[1:], False]
    j = np.nonzero(same_next & ~same_prev & ~after_pair)[0]
    h1, h2 = order[j], order[j + 1]
    consistent = a[h1] == b[h2]
    return h1[consistent], h2[consistent], keys


def _corner_angle(p: np.ndarray, q: np.ndarray, apex: np.ndarray) -> np.ndarray:
    u, v = p - apex, q - apex
    cos = np.einsum("ij,ij->i", u, v) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-300)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def delaunay_flips(points: np.ndarray, faces: np.ndarray, locked_keys: np.ndarray | None = None,
                   max_passes: int = 100) -> tuple[np.ndarray, int]:
    """Swap interior edges whose opposite angles sum to more than pi, until none is left.

    points : (n, 3); faces : (m, 3) patch faces (their boundary edges are never touched).
    locked_keys : undirected edge keys (``topology.edge_keys`` with n = len(points)) that must
        not be created, e.g. mesh edges outside the patch joining two of its boundary vertices.
    Each pass flips an independent set of edges (no face takes part in two flips).
    Returns (faces, number of flips).
    """
    faces = np.array(faces, dtype=np.int64)
    n = len(points)
    locked = np.zeros(0, np.int64) if locked_keys is None else np.asarray(locked_keys, np.int64)
    total = 0
    for _ in range(max_passes):
        h1, h2, keys = _interior_edges(faces, n)
        if len(h1) == 0:
            break
        a, b = faces.ravel()[h1], faces.ravel()[h2]  # edge a -> b in face f1, b -> a in face f2
        f1, f2 = h1 // 3, h2 // 3
        c1 = faces[f1, (h1 % 3 + 2) % 3]
        c2 = faces[f2, (h2 % 3 + 2) % 3]
        excess = (_corner_angle(points[a], points[b], points[c1])
                  + _corner_angle(points[a], points[b], points[c2]) - np.pi)
        new_keys = topology.edge_keys(c1, c2, n)
        want = (excess > 1e-9) & (c1 != c2) & ~np.isin(new_keys, keys) & ~np.isin(new_keys, locked)
        if not want.any():
            break
        cand = np.nonzero(want)[0]
        # independent set: an edge flips when it has the largest excess on both of its faces
        priority = excess[cand] + 1e-12 * np.arange(len(cand)) / max(len(cand), 1)
        best = np.full(len(faces), -np.inf)
        np.maximum.at(best, f1[cand], priority)
        np.maximum.at(best, f2[cand], priority)
        sel = cand[(best[f1[cand]] == priority) & (best[f2[cand]] == priority)]
        _, first = np.unique(new_keys[sel], return_index=True)
        sel = sel[np.sort(first)]
        aa, bb, cc1, cc2 = faces.ravel()[h1[sel]], faces.ravel()[h2[sel]], c1[sel], c2[sel]
        faces[f1[sel]] = np.stack([aa, cc2, cc1], axis=1)
        faces[f2[sel]] = np.stack([cc2, bb, cc1], axis=1)
        total += len(sel)
    return faces, total


def refine_patches(points: np.ndarray, sigma: np.ndarray, faces: np.ndarray,
                   locked_keys: np.ndarray | None = None, density: float = DENSITY,
                   max_rounds: int = 40, max_vertices: int = 2_000_000):
    """Liepa refinement of patch triangles.

    points : (n, 3) patch vertices (boundary vertices first); sigma : (n,) target edge length at
    each vertex (mean length of the mesh edges at a boundary vertex); faces : (m, 3) patch faces.
    A triangle is split at its centroid c when density * |c - v| exceeds both sigma(c) and
    sigma(v) for each of its corners v; sigma(c) is the mean of the corners'.
    Returns (points, sigma, faces) with new vertices appended.
    """
    points = np.array(points, dtype=np.float64)
    sigma = np.array(sigma, dtype=np.float64)
    faces, _ = delaunay_flips(points, faces, locked_keys)
    n0 = len(points)
    for _ in range(max_rounds):
        corners = points[faces]
        centroid = corners.mean(axis=1)
        s_c = sigma[faces].mean(axis=1)
        reach = density * np.linalg.norm(corners - centroid[:, None, :], axis=2)
        split = np.all(reach > s_c[:, None], axis=1) & np.all(reach > sigma[faces], axis=1)
        if not split.any() or len(points) + int(split.sum()) > max_vertices:
            break
        idx = np.nonzero(split)[0]
        x = len(points) + np.arange(len(idx))
        points = np.vstack([points, centroid[idx]])
        sigma = np.concatenate([sigma, s_c[idx]])
        a, b, c = faces[idx, 0], faces[idx, 1], faces[idx, 2]
        faces = np.vstack([np.delete(faces, idx, axis=0), np.stack([a, b, x], 1), np.stack([b, c, x], 1),
                           np.stack([c, a, x], 1)])
        # locked keys were computed for the original vertex count; keep them comparable
        faces, _ = delaunay_flips(points, faces, _rekey(locked_keys, n0, len(points)))
    return points, sigma, faces


def _rekey(keys: np.ndarray | None, n_old: int, n_new: int) -> np.ndarray | None:
    if keys is None or len(keys) == 0:
        return keys
    lo, hi = np.divmod(np.asarray(keys, np.int64), n_old)
    return lo * n_new + hi
