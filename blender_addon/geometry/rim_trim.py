"""Rim trims: grow a hole by the scan faces around rim vertices whose rim forces a bad fill triangle.

A fill triangle on a rim edge e long, its apex a fill edge length s away, has an angle of about
2 atan(e / 2s) opposite e (the refinement splits a triangle while density x its centroid's
distance to a corner exceeds the local edge length h, so an equilateral fill triangle ends at
s = sqrt(3) h / density); two rim vertices e apart across a narrow neck of the hole are joined by
a fill edge that short; a rim corner of c degrees is an angle of the triangle that fills it. So
each rim vertex has a bound on the fill it allows, ``q`` = the smallest of its rim corner and
what its two rim edges and its nearest other rim vertex allow. Where ``q`` is under the fill's
angle target, the faces around a few vertices (their stars: a run of one to three rim vertices
at or beside it, or the vertices joined to it by edges that short, whichever allows most) are
removed: those vertices leave the mesh, the stars' outer edges (of the scan's own size) become
rim with the removed faces' angles as corners, and the fill covers the stars with its faired
patch. Every other vertex keeps its position and no face is changed, so the scanned surface
outside the trimmed stars is exactly the input's.

A trim is made only where it raises the smallest ``q`` of the rim vertices it touches, the faces
are editable and the hole stays one simple loop: the removed faces' old rim edges are one run of
the loop and their new rim edges one simple path between that run's ends, through vertices on no
other boundary. Trims of one round touch disjoint rim pieces; a few rounds let a trim fix what
the last one left.
"""
from __future__ import annotations

import math

import numpy as np

from .boundary import find_boundary_loops
from .topology import corner_angles

ANGLE_TARGET_DEG = 20.0  # the fill's aim for every angle of its triangles (issue 20.5)
ROUNDS = 4
# an edge this short against the fill's edge length s allows less than the target: 2 atan(e / 2s) < 20 deg
SHORT_RATIO = 2.0 * np.tan(np.radians(ANGLE_TARGET_DEG / 2.0))


def _rings(mark: np.ndarray, faces: np.ndarray, live: np.ndarray, rings: int) -> np.ndarray:
    """The ``live`` faces touching the vertices ``mark`` (bool, grown in place) after it has grown by
    ``rings`` rings of faces."""
    for _ in range(rings):
        mark[faces[live[mark[faces[live]].any(axis=1)]].ravel()] = True
    return live[mark[faces[live]].any(axis=1)]


class _Rim:
    """The live faces around the hole loops: per-vertex rim corners, face lists near the rims."""

    def __init__(self, vertices, points, faces, alive, hole_vertex, border_vertex, spacing):
        n = len(vertices)
        self.vertices, self.faces = vertices, faces
        self.spacing, self.points = spacing, points
        live = np.flatnonzero(alive)
        all_loops = find_boundary_loops(faces[live], n)
        self.on_loops = np.bincount(np.concatenate(all_loops), minlength=n) if all_loops else np.zeros(n, np.int64)
        self.loops = [l for l in all_loops if hole_vertex[l].any() and not border_vertex[l].any()]
        angles = corner_angles(vertices, faces[live])
        self.corner = 360.0 - np.bincount(faces[live].ravel(), weights=angles.ravel(), minlength=n)
        # complete face lists of the rim vertices and two rings around them (a trim's stars and their links)
        mark = np.zeros(n, bool)
        if self.loops:
            mark[np.concatenate(self.loops)] = True
        rows = _rings(mark, faces, live, 2)
        self.faces_of: dict[int, list[int]] = {}
        for f, tri in zip(rows.tolist(), faces[rows].tolist()):
            for v in tri:
                self.faces_of.setdefault(v, []).append(f)
        self.face_angles = dict(zip(live.tolist(), angles))
        self.neck: dict[int, tuple[float, int]] = {}
        for loop in self.loops:
            pts = loop.tolist()
            nbrs = [(pts[j - 1], pts[(j + 1) % len(pts)]) for j in range(len(pts))]
            self.neck.update(zip(pts, self.necks(pts, loop, nbrs)))

    def h(self, a, b):
        return 0.5 * (self.spacing[a] + self.spacing[b])

    def length(self, a, b):
        return math.dist(self.points[a], self.points[b])

    def allows(self, length, a, b):
        """The angle (deg) opposite an edge of this length, at a vertex and its neighbour a and b, in
        a fill triangle whose apex is the fill's edge length away (scalar maths: called for every rim
        vertex a trim touches)."""
        return math.degrees(2.0 * math.atan(length / (self.spacing[a] + self.spacing[b])))

    def q(self, prev, v, nxt, corner=None, neck=None):
        c = self.corner[v] if corner is None else corner
        if neck is None:
            neck = self.neck.get(v, (math.inf, v))
        return min(c, self.allows(self.length(prev, v), prev, v), self.allows(self.length(v, nxt), v, nxt),
                   self.allows(neck[0], v, neck[1]))

    def necks(self, points: list[int], loop_vertices: np.ndarray, neighbours: list[tuple[int, int]]):
        """(distance, vertex) to the nearest vertex of the loop other than each point and its two
        rim neighbours: the fill joins rim vertices that close by a short edge of its own."""
        p = self.vertices[points]
        d = np.linalg.norm(p[:, None] - self.vertices[loop_vertices][None], axis=2)
        skip = np.c_[points, np.asarray(neighbours, np.int64).reshape(-1, 2)]
        d[(loop_vertices[None, None, :] == skip[:, :, None]).any(axis=1)] = np.inf
        k = np.argmin(d, axis=1)
        return [(float(d[i, k[i]]), int(loop_vertices[k[i]])) for i in range(len(points))]

    def short_neighbours(self, x):
        around = {u for f in self.faces_of.get(x, []) for u in self.faces[f].tolist()} - {x}
        return [u for u in around if self.length(x, u) < SHORT_RATIO * self.h(x, u)]


def _trim_option(rim: _Rim, loop, position, gone, editable, used, border_vertex):
    """(new smallest q, old smallest q, removed faces, gone vertices, new rim path) for removing
    the stars of ``gone``, or None where not allowed (module doc)."""
    L = len(loop)
    gone = set(gone)
    if L < 5 or any(rim.on_loops[x] > 1 or border_vertex[x] or used[x] for x in gone):
        return None
    removed = sorted({f for x in gone for f in rim.faces_of.get(x, [])})
    if not removed or not editable[removed].all() or len(removed) > 24:
        return None
    # edges of the removed faces: how many faces each has in all and among the removed
    count_all, count_removed = {}, {}
    for f in removed:
        tri = rim.faces[f].tolist()
        for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
            key = (min(a, b), max(a, b))
            count_removed[key] = count_removed.get(key, 0) + 1
            if key not in count_all:
                count_all[key] = len(set(rim.faces_of.get(a, [])) & set(rim.faces_of.get(b, [])))
    if any(c > 2 for c in count_all.values()):
        return None  # an edge of three faces: not a surface to cut
    old_rim = [k for k, c in count_all.items() if c == 1]
    new_rim = [k for k, c in count_all.items() if c == 2 and count_removed[k] == 1]
    # the old rim edges must be one run of the loop: positions j of edges (loop[j], loop[j + 1])
    where = {int(v): j for j, v in enumerate(loop.tolist())}
    runs = []
    for a, b in old_rim:
        if a not in where or b not in where:
            return None
        ja, jb = where[a], where[b]
        if (ja + 1) % L == jb:
            runs.append(ja)
        elif (jb + 1) % L == ja:
            runs.append(jb)
        else:
            return None
    runs = sorted(runs)
    if not runs or len(runs) >= L - 2:
        return None
    gaps = [(runs[(i + 1) % len(runs)] - runs[i]) % L for i in range(len(runs))]
    if len(runs) > 1 and sorted(gaps)[:-1] != [1] * (len(runs) - 1):
        return None
    start = runs[(int(np.argmax(gaps)) + 1) % len(runs)] if len(runs) > 1 else runs[0]
    first, last = int(loop[start]), int(loop[(start + len(runs)) % L])
    # the new rim edges must be one simple path first -> last through vertices on no boundary
    nbr: dict[int, list[int]] = {}
    for a, b in new_rim:
        nbr.setdefault(a, []).append(b)
        nbr.setdefault(b, []).append(a)
    if first not in nbr or last not in nbr or first in gone or last in gone:
        return None
    path, prev, at = [first], -1, first
    while at != last:
        step = [u for u in nbr[at] if u != prev]
        if len(nbr[at]) != (1 if at == first else 2) or len(step) != 1:
            return None
        prev, at = at, step[0]
        path.append(at)
        if len(path) > len(nbr):
            return None
    if len(path) != len(nbr) or len(nbr[last]) != 1 or (rim.on_loops[path[1:-1]] != 0).any():
        return None
    if used[path].any():
        return None
    # a vertex all of whose faces go (a rim ear inside the run) leaves the mesh too
    loose = {v for f in removed for v in rim.faces[f].tolist()} - gone - set(path)
    removed_set = set(removed)
    if any(not set(rim.faces_of.get(v, [])) <= removed_set or border_vertex[v] for v in loose):
        return None
    gone |= loose
    gained: dict[int, float] = {}
    for f in removed:
        for v, angle in zip(rim.faces[f].tolist(), rim.face_angles[f]):
            gained[v] = gained.get(v, 0.0) + angle
    before_ix = [(start + k) % L for k in range(len(runs) + 1)]  # the vertices whose q changes
    before = min(rim.q(int(loop[i - 1]), int(loop[i]), int(loop[(i + 1) % L])) for i in before_ix)
    ext = [int(loop[start - 1])] + path + [int(loop[(start + len(runs) + 1) % L])]
    inner = {int(loop[(start + k) % L]) for k in range(1, len(runs))}
    new_loop = np.array([v for v in loop.tolist() if v not in inner] + path[1:-1])
    necks = rim.necks(path, new_loop, [(ext[i - 1], ext[i + 1]) for i in range(1, len(ext) - 1)])
    after = min(rim.q(ext[i - 1], ext[i], ext[i + 1], rim.corner[ext[i]] + gained[ext[i]], necks[i - 1])
                for i in range(1, len(ext) - 1))
    return after, before, removed, sorted(gone), path


def trim_rims(vertices, faces, alive, hole_vertex, border_vertex, target, editable, density):
    """Remove rim stars (module doc). faces (m, 3); alive (m,) bool, the faces still there (updated
    in place); target (n,) the local edge length h, density the refinement's; returns the vertices
    the trims left unused, in trim order."""
    dropped: list[int] = []
    n = len(vertices)
    spacing = np.sqrt(3.0) / density * np.asarray(target)
    # the faces within a few rings of the holes, wide enough that the trims (a ring per round at
    # most) never reach the cut: the rest of the scan cannot take part
    live = np.flatnonzero(alive)
    region = _rings(hole_vertex.copy(), faces, live, 2 * ROUNDS + 4)
    faces, editable = faces[region], np.asarray(editable)[region]
    sub_alive = np.ones(len(region), bool)
    near = np.unique(faces)
    points = dict(zip(near.tolist(), vertices[near].tolist()))  # Python floats for the scalar maths
    spacing = dict(zip(near.tolist(), spacing[near].tolist()))
    for _ in range(ROUNDS):
        rim = _Rim(vertices, points, faces, sub_alive, hole_vertex, border_vertex, spacing)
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
        for _, li, j in candidates:
            loop = rim.loops[li]
            L = len(loop)
            at = [int(loop[(j + k) % L]) for k in range(-2, 3)]
            # runs of one to three rim vertices at or beside this one, and its cluster of vertices as close
            choices = [set(at[a:a + k]) for k in (1, 2, 3) for a in range(5 - k + 1) if a <= 3 and a + k >= 2]
            choices.append({at[2], *rim.short_neighbours(at[2])})
            best = None
            for gone in choices:
                option = _trim_option(rim, loop, j, gone, editable, used, border_vertex)
                if option is not None and option[0] > option[1] + 1e-9 and (best is None or option[0] > best[0]):
                    best = option
            if best is None:
                continue
            _, _, removed, gone, path = best
            sub_alive[removed] = False
            alive[region[removed]] = False
            dropped += gone
            used[gone + path] = True
            trimmed += 1
        if not trimmed:
            break
    return dropped
