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


def _batched_tables(p: np.ndarray, nb: np.ndarray, sizes: np.ndarray, forbidden: np.ndarray | None):
    """Dynamic programme for h loops at once, padded to N points.

    p, nb : (h, N, 3); sizes : (h,) loop lengths; forbidden : (h, N, N) or None.
    Returns (worst (h, N, N), apex (h, N, N)); entry [0, n-1] of each loop is its answer.
    """
    h, N = p.shape[:2]
    worst = np.full((h, N, N), np.inf)
    area = np.full((h, N, N), np.inf)
    apex = np.full((h, N, N), -1, np.int64)
    normal = np.zeros((h, N, N, 3))
    i1 = np.arange(N - 1)
    worst[:, i1, i1 + 1] = 0.0
    area[:, i1, i1 + 1] = 0.0
    normal[:, i1, i1 + 1] = nb[:, i1]
    last = sizes - 1
    for d in range(2, N):
        live = np.nonzero(last >= d)[0]  # loops long enough for this span
        if len(live) == 0:
            break
        L = live[:, None, None]
        i = np.arange(N - d)
        k = i + d
        m = i[:, None] + np.arange(1, d)[None, :]
        ii, kk = np.broadcast_to(i[:, None], m.shape), np.broadcast_to(k[:, None], m.shape)
        P = p[live]
        cross = np.cross(P[:, m] - P[:, ii], P[:, kk] - P[:, ii])
        tri_area = 0.5 * np.linalg.norm(cross, axis=-1)
        tri_n = _unit(cross)
        w = np.maximum.reduce([worst[L, ii, m], worst[L, m, kk],
                               _bend(tri_n, normal[L, ii, m]), _bend(tri_n, normal[L, m, kk])])
        # the span closing a loop (0, n-1) also borders the mesh along the loop edge (n-1, 0)
        closing = np.nonzero(last[live] == d)[0]
        if len(closing):
            close_n = nb[live[closing], d][:, None, :]
            w[closing, 0] = np.maximum(w[closing, 0], _bend(tri_n[closing, 0], close_n))
        a = area[L, ii, m] + area[L, m, kk] + tri_area
        best_w = w.min(axis=2, keepdims=True)
        a = np.where(w <= best_w + _TIE, a, np.inf)
        choice = np.argmin(a, axis=2)
        g, r = np.meshgrid(np.arange(len(live)), np.arange(len(i)), indexing="ij")
        bw, ba = w[g, r, choice], a[g, r, choice]
        if forbidden is not None:
            f = forbidden[live][:, i, k]
            f[closing, 0] = False
            bw = np.where(f, np.inf, bw)
        worst[live[:, None], i[None, :], k[None, :]] = bw
        area[live[:, None], i[None, :], k[None, :]] = ba
        apex[live[:, None], i[None, :], k[None, :]] = m[r, choice]
        normal[live[:, None], i[None, :], k[None, :]] = tri_n[g, r, choice]
    return worst, apex


def triangulate_loops(loops: list[tuple[np.ndarray, np.ndarray | None, np.ndarray | None]]) -> list[np.ndarray]:
    """Minimum-weight triangulations of several loops, computed together by similar length.

    loops : list of (points (n, 3) in hole order, edge_normals (n, 3) or None, forbidden (n, n)
        or None), where edge_normals[j] is the unit normal of the mesh face outside loop edge
        (j, j+1) (zeros where unknown) and forbidden marks chords that already exist as mesh
        edges (avoided unless no triangulation can avoid them).
    Returns per loop (n-2, 3) triangles of loop-local indices.
    """
    out: list[np.ndarray | None] = [None] * len(loops)
    sizes = np.array([len(p) for p, _, _ in loops])
    for j in np.nonzero(sizes <= 3)[0]:
        out[j] = np.array([[0, 1, 2]], np.int64) if sizes[j] == 3 else np.zeros((0, 3), np.int64)
    todo = np.nonzero(sizes > 3)[0]
    # batches of similar length waste little on padding
    bins = np.floor(np.log(np.maximum(sizes[todo], 1)) / np.log(1.3)).astype(int)
    for b in np.unique(bins):
        members = todo[bins == b]
        N = int(sizes[members].max())
        p = np.zeros((len(members), N, 3))
        nb = np.zeros((len(members), N, 3))
        forb = np.zeros((len(members), N, N), bool)
        any_forbidden = False
        for r, j in enumerate(members):
            pts, normals, forbidden = loops[j]
            n = len(pts)
            p[r, :n] = pts
            if normals is not None:
                nb[r, :n] = normals
            if forbidden is not None:
                forb[r, :n, :n] = forbidden
                any_forbidden = any_forbidden or bool(forbidden.any())
        worst, apex = _batched_tables(p, nb, sizes[members], forb if any_forbidden else None)
        for r, j in enumerate(members):
            n = int(sizes[j])
            if np.isfinite(worst[r, 0, n - 1]) and apex[r, 0, n - 1] >= 0:
                out[j] = _collect(apex[r], n)
            elif any_forbidden:  # no triangulation avoids the existing chords: allow them
                out[j] = triangulate_loops([(loops[j][0], loops[j][1], None)])[0]
            else:
                out[j] = _fan(n)
    return out


def triangulate_loop(points: np.ndarray, edge_normals: np.ndarray | None = None,
                     forbidden: np.ndarray | None = None) -> np.ndarray:
    """Triangles (n-2, 3) of loop-local indices for one loop (see :func:`triangulate_loops`)."""
    return triangulate_loops([(np.asarray(points, dtype=np.float64), edge_normals, forbidden)])[0]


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


def _pieces(points: np.ndarray, normals: np.ndarray, forbidden, max_dp: int):
    """Cut a loop by chords into pieces of at most max_dp points: list of (loop indices, normals, forbidden)."""
    n = len(points)
    if n <= max_dp:
        return [(np.arange(n), normals, forbidden)]
    i, k = _split_chord(points)
    out = []
    for part in (np.arange(i, k + 1), np.r_[np.arange(k, n), np.arange(0, i + 1)]):
        part_nb = normals[part].copy()
        part_nb[-1] = 0.0  # the chord itself has no mesh face outside it
        sub = None if forbidden is None else forbidden[np.ix_(part, part)]
        out += [(part[idx], nb, f) for idx, nb, f in _pieces(points[part], part_nb, sub, max_dp)]
    return out


def triangulate_holes(loops: list[tuple[np.ndarray, np.ndarray | None, np.ndarray | None]],
                      max_dp: int = 120) -> list[np.ndarray]:
    """Like :func:`triangulate_loops`, cutting loops longer than ``max_dp`` by short chords
    first so the cubic programme stays affordable."""
    pieces, owner = [], []
    for j, (points, normals, forbidden) in enumerate(loops):
        points = np.asarray(points, dtype=np.float64)
        normals = np.zeros((len(points), 3)) if normals is None else np.asarray(normals, dtype=np.float64)
        for idx, nb, f in _pieces(points, normals, forbidden, max_dp):
            pieces.append((idx, (points[idx], nb, f)))
            owner.append(j)
    tris = triangulate_loops([piece for _, piece in pieces])
    out: list[list[np.ndarray]] = [[] for _ in loops]
    for (idx, _), t, j in zip(pieces, tris, owner):
        out[j].append(idx[t])
    return [np.concatenate(t) if t else np.zeros((0, 3), np.int64) for t in out]
