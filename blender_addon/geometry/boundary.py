"""Boundary loops of a triangle mesh: ordered vertex loops, their sizes, and which are holes.

A loop is listed in *hole order*: consecutive vertices (l[j], l[j+1]) run opposite to the mesh
face that owns the boundary edge, so a patch triangle (l[i], l[m], l[k]) with i < m < k is
oriented like the surrounding surface.
"""
from __future__ import annotations

from dataclasses import dataclass, asdict

import numpy as np

from . import topology


@dataclass(kw_only=True)
class LoopStats:
    """Size of one boundary loop (lengths in mm, area in mm^2)."""

    edge_count: int
    perimeter: float
    area: float  # area of the loop's vector area (its projection onto its best-fit plane)
    diameter: float  # largest distance between two loop vertices
    mean_edge_length: float
    max_edge_length: float

    def to_dict(self) -> dict:
        return asdict(self)


def boundary_half_edges(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Indices of half-edges whose undirected edge belongs to one face only."""
    _, counts = topology.edge_face_counts(faces, n_vertices)
    return np.nonzero(counts == 1)[0]


def _pair_at_vertices(in_vertex, in_fan, out_vertex, out_fan):
    """For each incoming boundary edge, the outgoing edge that continues it (or -1).

    Edges are paired inside the same vertex fan first, so loops through a bow-tie vertex stay
    separate; any left-over counts mismatch (inconsistent orientation) leaves dead ends.
    """
    n_in, n_out = len(in_vertex), len(out_vertex)
    oi = np.lexsort((in_fan, in_vertex))
    oo = np.lexsort((out_fan, out_vertex))
    iv, ov = in_vertex[oi], out_vertex[oo]
    # rank of each edge among the edges of its vertex
    def ranks(sorted_v):
        first = np.r_[True, sorted_v[1:] != sorted_v[:-1]]
        idx = np.arange(len(sorted_v))
        return idx - np.maximum.accumulate(np.where(first, idx, 0))
    ri, ro = ranks(iv), ranks(ov)
    k_in = topology.directed_keys(iv, ri, max(n_in, n_out) + 1)
    k_out = topology.directed_keys(ov, ro, max(n_in, n_out) + 1)
    pos = np.searchsorted(k_out, k_in)
    pos_c = np.minimum(pos, max(n_out - 1, 0))
    hit = (pos < n_out) & (k_out[pos_c] == k_in) if n_out else np.zeros(n_in, bool)
    succ = np.full(n_in, -1, np.int64)
    succ[oi[hit]] = oo[pos_c[hit]]
    return succ


def _cycles(succ: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Label each element of a successor map by its cycle (-1 when it runs into a dead end) and
    give its distance to the end of the cycle when cut just before the cycle's smallest element."""
    n = len(succ)
    steps = max(int(np.ceil(np.log2(max(n, 2)))) + 1, 1)
    dead = succ < 0
    p = np.where(dead, np.arange(n), succ)
    low = np.arange(n)
    reach = p.copy()
    for _ in range(steps):
        low = np.minimum(low, low[reach])
        reach = reach[reach]
    on_cycle = ~dead[reach] & ~dead
    # chains into a dead end were absorbed by it; their jump target is a dead element
    label = np.where(on_cycle, low, -1)
    # list ranking: cut each cycle before its smallest element (the head)
    p = np.where(on_cycle, succ, np.arange(n))
    head = on_cycle & (np.arange(n) == label)
    terminal = on_cycle & head[np.where(on_cycle, succ, 0)]
    p = np.where(terminal | ~on_cycle, np.arange(n), p)
    dist = np.where(terminal | ~on_cycle, 0, 1)
    for _ in range(steps):
        dist = dist + dist[p]
        p = p[p]
    return label, dist


def _split_at_repeats(loop: np.ndarray) -> list[np.ndarray]:
    """A closed walk visiting a vertex twice -> simple loops (cut off at each repeat)."""
    out, stack, seen = [], [], {}
    for v in loop.tolist():
        if v in seen:
            cut = seen[v]
            piece = stack[cut:]
            for u in piece[1:]:
                seen.pop(u, None)
            del stack[cut + 1:]
            if len(piece) >= 3:
                out.append(np.array(piece, np.int64))
        else:
            seen[v] = len(stack)
            stack.append(v)
    if len(stack) >= 3:
        out.append(np.array(stack, np.int64))
    return out


def find_boundary_loops(faces, n_vertices: int | None = None) -> list[np.ndarray]:
    """Ordered boundary loops: list of (k,) int64 vertex indices, in hole order (see module doc).

    Copes with bad topology: loops meeting at a bow-tie vertex are separated by vertex fan,
    walks that revisit a vertex are cut into simple loops, and boundary chains that never close
    (inconsistently oriented faces) are left out.
    """
    faces = topology.as_faces(faces)
    if n_vertices is None:
        n_vertices = int(faces.max()) + 1 if faces.size else 0
    if len(faces) == 0:
        return []
    h = boundary_half_edges(faces, n_vertices)
    if len(h) == 0:
        return []
    a, b = topology.half_edges(faces)
    # mesh half-edge a->b in face f becomes hole edge b->a; its start corner is the b corner of f
    end_corner = 3 * (h // 3) + (h % 3 + 1) % 3
    start_v, end_v = b[h], a[h]
    if len(np.unique(start_v)) == len(start_v):
        start_fan = end_fan = np.zeros(len(h), np.int64)  # no vertex where loops meet: pairing is unique
    else:
        fans = topology.corner_fans(faces, n_vertices)
        start_fan, end_fan = fans[end_corner], fans[h]
    succ = _pair_at_vertices(end_v, end_fan, start_v, start_fan)
    label, dist = _cycles(succ)
    keep = label >= 0
    idx = np.nonzero(keep)[0]
    order = idx[np.lexsort((-dist[idx], label[idx]))]
    lab = label[order]
    cuts = np.nonzero(np.r_[True, lab[1:] != lab[:-1]])[0]
    loops = []
    for piece in np.split(start_v[order], cuts[1:]):
        if len(np.unique(piece)) == len(piece):
            if len(piece) >= 3:
                loops.append(piece.astype(np.int64))
        else:
            loops.extend(_split_at_repeats(piece))
    return loops


def loop_stats(vertices: np.ndarray, loop: np.ndarray, max_points_for_diameter: int = 400) -> LoopStats:
    """Perimeter, area, edge count, diameter and edge lengths of one loop (the diameter of a
    loop with more than max_points_for_diameter vertices is taken over an even subsample)."""
    p = np.asarray(vertices, dtype=np.float64)[loop]
    edges = np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)
    centred = p - p.mean(axis=0)
    area = 0.5 * float(np.linalg.norm(np.cross(centred, np.roll(centred, -1, axis=0)).sum(axis=0)))
    q = p if len(p) <= max_points_for_diameter else p[np.linspace(0, len(p) - 1, max_points_for_diameter).astype(int)]
    diameter = max(float(np.sqrt(((q[:, None, :] - q[None, :, :]) ** 2).sum(-1)).max()), 0.0) if len(q) > 1 else 0.0
    return LoopStats(edge_count=len(loop), perimeter=float(edges.sum()), area=area, diameter=diameter,
                     mean_edge_length=float(edges.mean()), max_edge_length=float(edges.max()))
