"""Minimum-weight triangulation of a hole's boundary loop (Liepa 2003).

The weight of a triangulation is compared lexicographically: first its worst dihedral angle
(between neighbouring new triangles, and between new triangles and the mesh faces along the
loop), then its total area. Dynamic programming over loop spans is O(n^3); each span length is
one numpy step over all spans and all apex choices at once. Loops longer than ``max_dp`` are
cut by a short chord into two halves first, so big holes stay affordable.
"""
from __future__ import annotations

import numpy as np

_TIE = 1e-9  # worst-dihedral values closer than this count as equal, and area decides


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)


def _bend(n1: np.ndarray, n2: np.ndarray) -> np.ndarray:
    """1 - cos(dihedral) for unit normals: 0 flat, 2 folded back; 1 when a normal is unknown (zero)."""
    return 1.0 - np.einsum("...k,...k->...", n1, n2)


def triangulate_loop(points: np.ndarray, edge_normals: np.ndarray | None = None,
                     forbidden: np.ndarray | None = None) -> np.ndarray:
    """Triangles (n-2, 3) of loop-local indices for a loop of n >= 3 points.

    points : (n, 3) loop vertices in hole order.
    edge_normals : (n, 3) unit normal of the mesh face outside each loop edge (j, j+1); zeros
        where unknown.
    forbidden : (n, n) bool, chords (i, k) that must not become edges (they already exist in
        the mesh elsewhere); ignored if no triangulation avoids them.
    """
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    if n < 3:
        return np.zeros((0, 3), np.int64)
    if n == 3:
        return np.array([[0, 1, 2]], np.int64)
    nb = np.zeros((n, 3)) if edge_normals is None else np.asarray(edge_normals, dtype=np.float64)
    worst = np.full((n, n), np.inf)
    area = np.full((n, n), np.inf)
    apex = np.full((n, n), -1, np.int64)
    normal = np.zeros((n, n, 3))
    i1 = np.arange(n - 1)
    worst[i1, i1 + 1] = 0.0
    area[i1, i1 + 1] = 0.0
    normal[i1, i1 + 1] = nb[i1]
    for d in range(2, n):
        i = np.arange(n - d)
        k = i + d
        m = i[:, None] + np.arange(1, d)[None, :]
        ii, kk = np.broadcast_to(i[:, None], m.shape), np.broadcast_to(k[:, None], m.shape)
        cross = np.cross(p[m] - p[ii], p[kk] - p[ii])
        tri_area = 0.5 * np.linalg.norm(cross, axis=-1)
        tri_n = _unit(cross)
        w = np.maximum.reduce([worst[ii, m], worst[m, kk],
                               _bend(tri_n, normal[ii, m]), _bend(tri_n, normal[m, kk])])
        if d == n - 1:  # the closing loop edge (n-1, 0) borders the mesh too
            w = np.maximum(w, _bend(tri_n, nb[n - 1][None, None, :]))
        a = area[ii, m] + area[m, kk] + tri_area
        best_w = w.min(axis=1, keepdims=True)
        a = np.where(w <= best_w + _TIE, a, np.inf)
        choice = np.argmin(a, axis=1)
        rows = np.arange(len(i))
        bw, ba = w[rows, choice], a[rows, choice]
        if forbidden is not None and d < n - 1:
            bw = np.where(forbidden[i, k], np.inf, bw)
        worst[i, k], area[i, k] = bw, ba
        apex[i, k] = m[rows, choice]
        normal[i, k] = tri_n[rows, choice]
    if not np.isfinite(worst[0, n - 1]) or apex[0, n - 1] < 0:
        if forbidden is not None:
            return triangulate_loop(p, nb, None)
        return _fan(n)
    return _collect(apex, n)


def _collect(apex: np.ndarray, n: int) -> np.ndarray:
    tris, stack = [], [(0, n - 1)]
    while stack:
        i, k = stack.pop()
        if k - i < 2:
            continue
        m = int(apex[i, k])
        tris.append((i, m, k))
        stack.append((i, m))
        stack.append((m, k))
    return np.array(tris, np.int64)


def _fan(n: int) -> np.ndarray:
    j = np.arange(1, n - 1)
    return np.stack([np.zeros_like(j), j, j + 1], axis=1)


def _split_chord(p: np.ndarray) -> tuple[int, int]:
    """The chord (i, k) splitting the loop into two parts of at least a third each that is
    shortest compared with the loop length it cuts off."""
    n = len(p)
    i = np.arange(n)[:, None]
    off = np.arange(n // 3, n - n // 3 + 1)[None, :]
    k = (i + off) % n
    d = np.linalg.norm(p[i] - p[k], axis=-1)
    flat = int(np.argmin(d))
    a, b = int(i.ravel()[flat // off.shape[1]]), int(k.ravel()[flat])
    return min(a, b), max(a, b)


def triangulate_hole(points: np.ndarray, edge_normals: np.ndarray | None = None,
                     forbidden: np.ndarray | None = None, max_dp: int = 120) -> np.ndarray:
    """Like :func:`triangulate_loop`, cutting loops longer than ``max_dp`` by chords first."""
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    nb = np.zeros((n, 3)) if edge_normals is None else np.asarray(edge_normals, dtype=np.float64)
    if n <= max_dp:
        return triangulate_loop(p, nb, forbidden)
    i, k = _split_chord(p)
    first = np.arange(i, k + 1)
    second = np.r_[np.arange(k, n), np.arange(0, i + 1)]
    out = []
    for part in (first, second):
        # the chord itself has no mesh face outside it
        part_nb = nb[part].copy()
        part_nb[-1] = 0.0
        sub_forbidden = None if forbidden is None else forbidden[np.ix_(part, part)]
        out.append(part[triangulate_hole(p[part], part_nb, sub_forbidden, max_dp)])
    return np.concatenate(out)
