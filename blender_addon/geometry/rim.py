"""Rim edits before holes are filled, where the rim's own geometry rules out good new triangles.

A fill triangle on a rim edge much shorter than its neighbours is a needle, and one in a rim
corner narrower than 20 degrees has that corner as an angle, whatever the fill does. Two edits
fix such rims without changing the scanned surface:

* **merge**: a rim vertex and a rim neighbour (the next one, or the one after it across a slit
  one sliver triangle wide) closer than ``MERGE_RATIO`` x the local edge length become one: the
  mover's faces take the kept vertex, the face between them (degenerate then) is removed. Only
  where every moved face stays within ``SURFACE_TOLERANCE`` x the local edge length of its old
  plane (the measured change is reported), the faces keep their facing and the merge keeps the
  mesh manifold. The kept vertex keeps its position; the mover is left unused.
* **split**: a rim edge longer than ``SPLIT_OVER`` x the local edge length is cut into equal
  pieces near that length, and its face becomes a fan from the opposite corner: the pieces lie
  in the face's plane, so the surface is exactly the same. (Graded pieces, shorter towards
  short rim edges, were measured to make more needles, not fewer: the fill sizes its triangles
  by the rim's edge lengths.) Split vertices are points of the edge (a, b) at a fraction t.

A merge or a split is made only where every face it changes or makes keeps all its angles at
the fill's target (20 degrees): those faces count as new triangles. What merges cannot fix is
trimmed (:mod:`.rim_trim`): the faces around a rim vertex are removed and the fill covers them.

Original vertices keep their positions and indices. The edited face list is the input's in
order without the removed faces, edited faces rewritten in place (a split face's first piece),
then the further pieces of split faces (:class:`RimEdits` says which face each came from).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import topology
from .refine import DENSITY
from .rim_trim import ANGLE_TARGET_DEG, trim_rims

MERGE_RATIO = 0.35  # a fill triangle on a rim edge this short against its neighbours has an angle near 20 deg
SURFACE_TOLERANCE = 2e-3  # of the local edge length: 2 um at 1 mm triangles, far below a scan's noise
SPLIT_OVER = 1.5  # rim edges longer than this many local edge lengths are split
MAX_FLIP_COS = 0.5  # a merge may turn a moved face's normal by at most 60 degrees


@dataclass(kw_only=True)
class RimEdits:
    """What :func:`edit_rims` changed. Vertices n_vertices + i are split vertices:
    (1 - split_t[i]) * v[split_edges[i, 0]] + split_t[i] * v[split_edges[i, 1]]."""

    n_vertices: int = 0
    n_faces: int = 0
    split_edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    split_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    merged: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))  # (mover, kept) pairs
    # rim vertices whose faces (their star) were trimmed away: the fill covers the star (.rim_trim)
    trimmed: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    changed_faces: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # input faces rewritten
    removed_faces: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # input faces dropped
    piece_of: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # input face of each appended piece
    # largest distance of a moved corner from its faces' old planes (points of merged faces that
    # reach over a slit into the hole were measured up to 2x this from the nearest old face)
    surface_change_mm: float = 0.0

    @property
    def edited(self) -> bool:
        return bool(len(self.split_t) or len(self.merged) or len(self.trimmed))

    @property
    def unused_vertices(self) -> np.ndarray:
        """Input vertices no edited face uses any more (merged-away and trimmed ones)."""
        return np.concatenate([self.merged[:, 0], self.trimmed]).astype(np.int64)

    def face_source(self) -> np.ndarray:
        """Input face index of every edited face (the kept faces in order, then the pieces)."""
        kept = np.setdiff1d(np.arange(self.n_faces), self.removed_faces)
        return np.concatenate([kept, self.piece_of]).astype(np.int64)

    def to_dict(self) -> dict:
        return {"split_vertices": len(self.split_t), "merged_vertices": len(self.merged),
                "trimmed_vertices": len(self.trimmed), "trimmed": self.trimmed.tolist(),
                "split_edges": self.split_edges.tolist(), "split_t": [float(t) for t in self.split_t],
                "merged": self.merged.tolist(), "changed_faces": self.changed_faces.tolist(),
                "removed_faces": self.removed_faces.tolist(), "piece_of": self.piece_of.tolist(),
                "surface_change_mm": self.surface_change_mm}


def _faces_of(faces: np.ndarray, vertices_of_interest: np.ndarray, n: int) -> dict[int, list[int]]:
    mark = np.zeros(n, bool)
    mark[vertices_of_interest] = True
    f, k = np.nonzero(mark[faces])
    out: dict[int, list[int]] = {}
    for face, vertex in zip(f.tolist(), faces[f, k].tolist()):
        out.setdefault(vertex, []).append(face)
    return out


def _unit(n: np.ndarray) -> np.ndarray:
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)


def _merges(vertices, faces, loops, target, editable, on_loops):
    """Greedy merges, shortest first, no two touching the same face. Returns (mover, kept,
    removed faces, max deviation) lists."""
    n = len(vertices)
    candidates = []
    for loop in loops:
        L = len(loop)
        for step, least in ((1, 4), (2, 5)):
            if L < least:
                continue
            a, b = loop, np.roll(loop, -step)
            d = np.linalg.norm(vertices[a] - vertices[b], axis=1)
            h = np.minimum(target[a], target[b])
            for i in np.flatnonzero(d < MERGE_RATIO * h):
                mid = int(loop[(i + 1) % L]) if step == 2 else -1
                candidates.append((float(d[i]), int(a[i]), int(b[i]), mid, float(h[i])))
    if not candidates:
        return [], [], [], 0.0
    candidates.sort()
    involved = np.unique([c[1] for c in candidates] + [c[2] for c in candidates])
    faces_of = _faces_of(faces, involved, n)
    used_face = np.zeros(len(faces), bool)
    gone = np.zeros(n, bool)
    movers, kept, removed, worst = [], [], [], 0.0
    for _, u, w, mid, h in candidates:
        if gone[u] or gone[w]:
            continue
        best = None
        for mover, keep in ((u, w), (w, u)):
            if on_loops[mover] != 1:
                continue  # a vertex on two loops (a pinch) stays
            fm = faces_of.get(mover, [])
            drop = [f for f in fm if keep in faces[f]]
            rest = [f for f in fm if keep not in faces[f]]
            if used_face[fm].any() or used_face[faces_of.get(keep, [])].any() or not editable[fm].all():
                continue
            around_m = set(faces[fm].ravel().tolist()) - {mover}
            around_k = set(faces[faces_of.get(keep, [])].ravel().tolist()) - {keep}
            common = around_m & around_k
            if mid < 0:  # neighbours along a rim edge: one face between them, its apex their only common neighbour
                if len(drop) != 1 or common != set(faces[drop[0]].tolist()) - {mover, keep}:
                    continue
            elif drop or common != {mid}:  # across a slit: the slit's tip is their only common neighbour
                continue
            if not rest:
                continue
            old = faces[rest]
            new = np.where(old == mover, keep, old)
            n_old = topology.face_normals(vertices, old)
            n_new = _unit(topology.face_normals(vertices, new, unit=False))
            if (np.einsum("ij,ij->i", n_old, n_new) < MAX_FLIP_COS).any():
                continue
            if topology.triangle_min_angles(vertices, new).min() < ANGLE_TARGET_DEG:
                continue  # the faces a merge changes are new triangles too: as well shaped as the fill's
            deviation = float(np.abs(n_old @ (vertices[keep] - vertices[mover])).max())
            if deviation > SURFACE_TOLERANCE * h:
                continue
            if best is None or deviation < best[0]:
                best = (deviation, mover, keep, drop, rest)
        if best is None:
            continue
        deviation, mover, keep, drop, rest = best
        worst = max(worst, deviation)
        for f in rest:
            faces[f][faces[f] == mover] = keep
        faces_of.setdefault(keep, []).extend(rest)
        for f in drop:
            faces_of[keep].remove(f)
        used_face[faces_of.get(mover, [])] = True
        used_face[faces_of[keep]] = True
        gone[mover] = True
        movers.append(mover)
        kept.append(keep)
        removed.extend(drop)
    return movers, kept, removed, worst


def _splits(vertices, faces, loops, target, editable):
    """Split points of long rim edges: list of (face, corner where the edge starts in the face,
    fractions along the face's edge)."""
    n = len(vertices)
    a, b = topology.half_edges(faces)
    directed = topology.directed_keys(a, b, n)
    order = np.argsort(directed)
    boundary_count = np.zeros(len(faces), np.int64)
    _, counts = topology.edge_face_counts(faces, n)
    np.add.at(boundary_count, np.flatnonzero(counts == 1) // 3, 1)
    out = []
    for loop in loops:
        nxt = np.roll(loop, -1)
        length = np.linalg.norm(vertices[nxt] - vertices[loop], axis=1)
        h = 0.5 * (target[loop] + target[nxt])
        for j in np.flatnonzero(length > SPLIT_OVER * h):
            # the mesh runs hole edge l[j] -> l[j+1] as l[j+1] -> l[j]
            key = topology.directed_keys(np.array([nxt[j]]), np.array([loop[j]]), n)[0]
            pos = np.searchsorted(directed, key, sorter=order)
            if pos >= len(order) or directed[order[pos]] != key:
                continue
            half = int(order[pos])
            face = half // 3
            if not editable[face] or boundary_count[face] != 1:
                continue  # a rim ear (two rim edges) is left whole
            k = max(int(np.rint(length[j] / h[j])), 2)  # equal pieces near the local edge length
            t = np.arange(1, k) / k
            corner = half % 3
            start, end, apex = faces[face, corner], faces[face, (corner + 1) % 3], faces[face, (corner + 2) % 3]
            chain = np.vstack([vertices[start], (1 - t)[:, None] * vertices[start] + t[:, None] * vertices[end],
                               vertices[end]])
            pieces = np.stack([np.arange(k), np.arange(1, k + 1), np.full(k, k + 1)], axis=1)
            if topology.triangle_min_angles(np.vstack([chain, vertices[apex]]), pieces).min() < ANGLE_TARGET_DEG:
                continue  # the pieces are new triangles too: as well shaped as the fill's, or the edge stays
            out.append((face, corner, t))
    return out


def edit_rims(vertices: np.ndarray, faces: np.ndarray, hole_loops: list[np.ndarray], all_loops: list[np.ndarray],
              target: np.ndarray, editable: np.ndarray | None = None, density: float = DENSITY):
    """Merge, trim and split along the rims of ``hole_loops`` (module doc, :mod:`.rim_trim`).

    target : (n,) local target edge length per vertex; editable : (m,) bool, faces that may be
    edited (default all); density : the refinement's (it sets the fill's edge length the trims
    judge rim edges against). Returns (vertices (n + s, 3), faces, RimEdits).
    """
    from .boundary import find_boundary_loops

    n, m = len(vertices), len(faces)
    editable = np.ones(m, bool) if editable is None else np.asarray(editable, bool)
    edits = RimEdits(n_vertices=n, n_faces=m)
    if not hole_loops:
        return vertices, faces, edits
    on_loops = np.bincount(np.concatenate(all_loops), minlength=n)
    work = faces.copy()
    movers, kept, removed, worst = _merges(vertices, work, hole_loops, target, editable, on_loops)
    keep_face = np.ones(m, bool)
    keep_face[removed] = False
    hole_vertex = np.zeros(n, bool)
    hole_vertex[np.concatenate(hole_loops)] = True
    border_vertex = np.zeros(n, bool)
    border = [l for l in all_loops if not any(l is h for h in hole_loops)]
    if border:
        border_vertex[np.concatenate(border)] = True
    # where no merge could fix a rim, the faces around a rim vertex go and the fill covers them
    trimmed = trim_rims(vertices, work, keep_face, hole_vertex, border_vertex, target, editable, density)
    removed = np.flatnonzero(~keep_face)
    changed = np.flatnonzero((work != faces).any(axis=1) & keep_face)
    kept_index = np.flatnonzero(keep_face)
    work, edit_ok = work[keep_face], editable[keep_face]
    # the hole loops after the merges and trims: the loops of the edited mesh through the holes' vertices
    loops = [l for l in find_boundary_loops(work, n) if hole_vertex[l].any() and not border_vertex[l].any()]
    splits = _splits(vertices, work, loops, target, edit_ok)
    new_points, split_edges, split_t, pieces, piece_of = [], [], [], [], []
    next_vertex = n
    for face, corner, fractions in splits:
        f = work[face].copy()
        # the face's own edge runs f[corner] -> f[corner + 1] (the hole runs it the other way)
        start, end, apex = f[corner], f[(corner + 1) % 3], f[(corner + 2) % 3]
        ids = next_vertex + np.arange(len(fractions))
        next_vertex += len(fractions)
        new_points.append((1.0 - fractions)[:, None] * vertices[start] + fractions[:, None] * vertices[end])
        split_edges += [(start, end)] * len(fractions)
        split_t.append(fractions)
        chain = np.r_[start, ids, end]
        fan = np.stack([chain[:-1], chain[1:], np.full(len(chain) - 1, apex)], axis=1)
        # keep the face's corner order: (start, end, apex) is a rotation of f
        work[face] = fan[0]
        pieces.append(fan[1:])
        piece_of += [int(kept_index[face])] * (len(fan) - 1)
    if splits:
        changed = np.union1d(changed, kept_index[[s[0] for s in splits]])
        vertices = np.vstack([vertices] + new_points)
        work = np.vstack([work] + pieces)
        edits.split_edges = np.asarray(split_edges, np.int64).reshape(-1, 2)
        edits.split_t = np.concatenate(split_t)
    edits.merged = np.stack([movers, kept], axis=1).astype(np.int64) if movers else edits.merged
    edits.trimmed = np.asarray(trimmed, np.int64)
    edits.changed_faces, edits.removed_faces = changed.astype(np.int64), removed
    edits.piece_of = np.asarray(piece_of, np.int64)
    edits.surface_change_mm = worst
    return vertices, work, edits
