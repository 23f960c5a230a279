"""Rim trims: grow a hole by the scan faces around a rim vertex whose rim forces a bad fill triangle.

A fill triangle on a rim edge e long, its apex about one local edge length h away, has an angle
of about 2 atan(e / 2h) opposite e; a rim corner of c degrees is an angle of the triangle that
fills it. So each rim vertex has a bound on the fill it allows, ``q`` = the smallest of its rim
corner and what its two rim edges allow. Where ``q`` is under the fill's angle target, the faces
around a rim vertex (its star) are removed: the vertex leaves the mesh, its link becomes rim
with the link's edges (of the scan's own size) and corners (the removed faces' angles), and the
fill covers the star with its faired patch. Every other vertex keeps its position and no face
is changed, so the scanned surface outside the trimmed stars is exactly the input's.

A trim is made only where it raises the smallest ``q`` of the rim vertices it touches, keeps the
mesh manifold (the star is one fan whose inner link vertices are not on any boundary, every link
edge has a face beyond it) and the faces are editable; trims of one round touch disjoint rim
pieces, and a few rounds let a trim fix what the last one left.
"""
from __future__ import annotations

import numpy as np

from .boundary import find_boundary_loops

ANGLE_TARGET_DEG = 20.0  # the fill's aim for every angle of its triangles (issue 20.5)
ROUNDS = 4


def corner_angles(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m, 3) interior angle of every face corner, degrees."""
    p = vertices[faces]
    out = np.empty(faces.shape)
    for k in range(3):
        u, w = p[:, (k + 1) % 3] - p[:, k], p[:, (k + 2) % 3] - p[:, k]
        cos = np.einsum("ij,ij->i", u, w) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1), 1e-300)
        out[:, k] = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return out


def edge_allows(length, h):
    """The angle (deg) opposite a rim edge of this length in a fill triangle whose apex is h away."""
    return np.degrees(2.0 * np.arctan(np.asarray(length) / (2.0 * np.asarray(h))))


class _Rim:
    """The live faces around the hole loops, with per-vertex corners and face lists."""

    def __init__(self, vertices, faces, alive, hole_vertex, border_vertex, target):
        n = len(vertices)
        self.vertices, self.faces, self.target = vertices, faces, target
        live = np.flatnonzero(alive)
        all_loops = find_boundary_loops(faces[live], n)
        self.on_loops = np.bincount(np.concatenate(all_loops), minlength=n) if all_loops else np.zeros(n, np.int64)
        self.loops = [l for l in all_loops if hole_vertex[l].any() and not border_vertex[l].any()]
        angles = corner_angles(vertices, faces[live])
        self.corner = 360.0 - np.bincount(faces[live].ravel(), weights=angles.ravel(), minlength=n)
        # faces of every rim vertex and of its neighbours (the stars a trim may remove)
        mark = np.zeros(n, bool)
        if self.loops:
            mark[np.concatenate(self.loops)] = True
        near = live[mark[faces[live]].any(axis=1)]
        mark[faces[near].ravel()] = True
        rows = live[mark[faces[live]].any(axis=1)]
        self.faces_of: dict[int, list[int]] = {}
        for f, tri in zip(rows.tolist(), faces[rows].tolist()):
            for v in tri:
                self.faces_of.setdefault(v, []).append(f)
        self.face_angles = dict(zip(live.tolist(), angles))

    def h(self, a, b):
        return 0.5 * (self.target[a] + self.target[b])

    def length(self, a, b):
        return float(np.linalg.norm(self.vertices[a] - self.vertices[b]))

    def q(self, prev, v, nxt, corner=None):
        c = self.corner[v] if corner is None else corner
        return min(c, float(edge_allows(self.length(prev, v), self.h(prev, v))),
                   float(edge_allows(self.length(v, nxt), self.h(v, nxt))))

    def chain(self, x, prev, nxt):
        """x's link from prev to nxt through its faces, or None when its star is not one fan."""
        star = self.faces_of.get(x, [])
        chain, faces_left, at = [prev], list(star), prev
        while at != nxt:
            step = [f for f in faces_left if at in self.faces[f]]
            if len(step) != 1:
                return None
            f = step[0]
            faces_left.remove(f)
            (at,) = set(self.faces[f].tolist()) - {x, at}
            chain.append(at)
        return chain if not faces_left else None


def _trim_option(rim: _Rim, loop, j, editable, used, border_vertex):
    """(new smallest q, star faces, x) for removing the star of loop[j], or None where not allowed."""
    L = len(loop)
    x, prev, nxt = int(loop[j]), int(loop[j - 1]), int(loop[(j + 1) % L])
    pp, nn = int(loop[j - 2]), int(loop[(j + 2) % L])
    if L < 5 or rim.on_loops[x] != 1 or border_vertex[x] or used[[x, prev, nxt]].any():
        return None
    star = rim.faces_of.get(x, [])
    if not star or not editable[star].all():
        return None
    chain = rim.chain(x, prev, nxt)
    if chain is None or used[chain].any() or (rim.on_loops[chain[1:-1]] != 0).any():
        return None
    for a, b in zip(chain[:-1], chain[1:]):  # a face beyond every link edge, or the mesh pinches
        beyond = set(rim.faces_of.get(a, [])) & set(rim.faces_of.get(b, [])) - set(star)
        if not beyond:
            return None
    gained = {}
    for f in star:
        for v, angle in zip(rim.faces[f].tolist(), rim.face_angles[f]):
            if v != x:
                gained[v] = gained.get(v, 0.0) + angle
    ext = [pp] + chain + [nn]
    new = min(rim.q(ext[i - 1], ext[i], ext[i + 1], rim.corner[ext[i]] + gained[ext[i]])
              for i in range(1, len(ext) - 1))
    return new, star, x, chain


def trim_rims(vertices, faces, alive, hole_vertex, border_vertex, target, editable):
    """Remove rim stars (module doc). faces (m, 3); alive (m,) bool, the faces still there (updated
    in place); returns the vertices the trims left unused, in trim order."""
    dropped: list[int] = []
    n = len(vertices)
    for _ in range(ROUNDS):
        rim = _Rim(vertices, faces, alive, hole_vertex, border_vertex, target)
        candidates = []
        for li, loop in enumerate(rim.loops):
            L = len(loop)
            for j in range(L):
                q = rim.q(int(loop[j - 1]), int(loop[j]), int(loop[(j + 1) % L]))
                if q < ANGLE_TARGET_DEG:
                    candidates.append((q, li, j))
        if not candidates:
            break
        candidates.sort()
        used = np.zeros(n, bool)
        trimmed = 0
        for q_old, li, j in candidates:
            loop = rim.loops[li]
            L = len(loop)
            best = None
            for k in (j, j - 1, j + 1):  # the vertex itself or a rim neighbour goes
                option = _trim_option(rim, loop, k % L, editable, used, border_vertex)
                if option is None:
                    continue
                kk = k % L
                before = min(rim.q(int(loop[i - 1]), int(loop[i]), int(loop[(i + 1) % L]))
                             for i in (kk - 1, kk, (kk + 1) % L))
                if option[0] > before + 1e-9 and (best is None or option[0] > best[0]):
                    best = option
            if best is None:
                continue
            _, star, x, chain = best
            alive[star] = False
            dropped.append(x)
            used[[x] + chain] = True
            trimmed += 1
        if not trimmed:
            break
    return dropped
