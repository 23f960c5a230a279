"""Repairs a scan mesh so hole filling and smoothing can trust its topology.

In order: merge vertices closer than a tolerance, drop faces that repeat a vertex, have no
area or repeat another face, split non-manifold edges and bow-tie vertices so every vertex has
one fan of faces and every edge at most two, and remove small islands.
"""
from __future__ import annotations

from dataclasses import dataclass, asdict

import numpy as np

from . import topology


@dataclass(kw_only=True)
class CleanupOptions:
    merge_distance_mm: float = 1e-4  # vertices in the same cell of this size are merged (0: exact duplicates only)
    zero_area_relative: float = 1e-10  # faces with area below this times the median edge length squared
    remove_duplicate_faces: bool = True
    split_non_manifold: bool = True
    min_island_faces: int = 20  # pieces with fewer faces are removed ...
    min_island_area_fraction: float = 0.001  # ... as are pieces with a smaller share of the total area
    remove_unused_vertices: bool = True

    def __post_init__(self):
        if self.merge_distance_mm < 0:
            raise ValueError(f"merge_distance_mm={self.merge_distance_mm} but expected >= 0")
        if not 0 <= self.min_island_area_fraction < 1:
            raise ValueError(f"min_island_area_fraction={self.min_island_area_fraction} but expected 0..1")


@dataclass(kw_only=True)
class CleanupReport:
    merged_vertices: int = 0
    repeated_vertex_faces: int = 0
    zero_area_faces: int = 0
    duplicate_faces: int = 0
    non_manifold_edges: int = 0
    non_manifold_vertices: int = 0
    vertex_copies_added: int = 0
    islands_removed: int = 0
    island_faces_removed: int = 0
    unused_vertices_removed: int = 0

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        parts = [f"{name.replace('_', ' ')}: {value}" for name, value in asdict(self).items() if value]
        return "mesh cleanup: " + ("; ".join(parts) if parts else "nothing to fix")


def merge_close_vertices(vertices: np.ndarray, faces: np.ndarray, distance: float):
    """Snap vertices to a grid of cell ``distance`` and merge those in one cell (exact
    duplicates when distance is 0). Two vertices closer than the cell but either side of a cell
    wall stay apart: this is meant for duplicated scan vertices, not for welding.
    Returns (vertices, faces, merged count); vertices keep their first occurrence's position."""
    key = vertices if distance == 0 else np.floor(vertices / distance)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    if len(first) == len(vertices):
        return vertices, faces, 0
    # keep the original vertex order for the survivors
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return vertices[first[order]], rank[inverse][faces], len(vertices) - len(first)


def _face_normals_dot(vertices, faces, f, g):
    n = topology.face_normals(vertices, faces)
    return np.einsum("ij,ij->i", n[f], n[g])


def _non_manifold_joins(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, int]:
    """For each edge with more than two faces, the half-edge pair to keep joined: the pair of
    oppositely oriented faces whose normals agree best. Returns ((k, 2) half-edges, count)."""
    a, b = topology.half_edges(faces)
    groups = topology.edge_groups(faces, len(vertices))
    size, first, order = groups.size, groups.first, groups.order
    if not (size > 2).any():
        return np.zeros((0, 2), np.int64), 0
    pairs = []
    for s in np.unique(size[size > 2]):  # one vectorised pass per fan size
        starts = first[size == s]
        members = order[starts[:, None] + np.arange(s)[None, :]]  # (g, s) half-edges
        i, j = np.triu_indices(s, 1)
        h1, h2 = members[:, i], members[:, j]
        opposite = a[h1] == b[h2]
        score = _face_normals_dot(vertices, faces, (h1 // 3).ravel(), (h2 // 3).ravel()).reshape(h1.shape)
        score = np.where(opposite, score, score - 10.0)
        best = np.argmax(score, axis=1)
        rows = np.arange(len(starts))
        pairs.append(np.stack([h1[rows, best], h2[rows, best]], axis=1))
    return np.vstack(pairs), int((size > 2).sum())


def split_non_manifold(vertices: np.ndarray, faces: np.ndarray):
    """Give every fan of faces around a vertex its own vertex copy.

    Faces around an edge with more than two faces keep only their best-matching pair joined.
    Returns (vertices, faces, non-manifold edges, non-manifold vertices, copies added).
    """
    n = len(vertices)
    joins, nm_edges = _non_manifold_joins(vertices, faces)
    fans = topology.corner_fans(faces, n, extra_joins=joins)
    corner_vertex = faces.ravel()
    # one output vertex per (vertex, fan); the first fan of each vertex keeps its index
    uniq, inverse = np.unique(fans, return_inverse=True)
    fan_vertex = corner_vertex[uniq]
    order = np.lexsort((uniq, fan_vertex))
    is_first = np.r_[True, fan_vertex[order][1:] != fan_vertex[order][:-1]]
    new_index = np.empty(len(uniq), np.int64)
    extra = order[~is_first]
    new_index[order[is_first]] = fan_vertex[order[is_first]]
    new_index[extra] = n + np.arange(len(extra))
    nm_vertices = len(np.unique(fan_vertex[extra]))
    out_vertices = np.vstack([vertices, vertices[fan_vertex[extra]]])
    return out_vertices, new_index[inverse.ravel()].reshape(-1, 3), nm_edges, nm_vertices, len(extra)


def remove_small_islands(vertices: np.ndarray, faces: np.ndarray, min_faces: int, min_area_fraction: float):
    """Drop connected pieces with too few faces or too little area (the largest always stays).
    Returns (faces, islands removed, faces removed)."""
    if len(faces) == 0:
        return faces, 0, 0
    label = topology.face_components(faces, len(vertices))
    uniq, inverse, count = np.unique(label, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    area = np.bincount(inverse, weights=topology.face_areas(vertices, faces))
    small = (count < min_faces) | (area < min_area_fraction * area.sum())
    small[np.argmax(area)] = False
    keep = ~small[inverse]
    return faces[keep], int(small.sum()), int((~keep).sum())


def clean_mesh(vertices, faces, options: CleanupOptions | None = None):
    """Repair a triangle mesh. vertices : (n, 3) mm; faces : (m, 3).

    Returns (vertices (k, 3) float64, faces (j, 3) int64, CleanupReport). Inputs are not modified.
    """
    options = options or CleanupOptions()
    vertices, faces = topology.as_mesh(vertices, faces)
    report = CleanupReport()
    vertices, faces, report.merged_vertices = merge_close_vertices(vertices, faces, options.merge_distance_mm)
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 2] == faces[:, 0])
    report.repeated_vertex_faces = int(repeated.sum())
    faces = faces[~repeated]
    if len(faces):
        edges = topology.unique_edges(faces)
        scale = float(np.median(np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1))) ** 2
        flat = topology.face_areas(vertices, faces) <= options.zero_area_relative * scale
        report.zero_area_faces = int(flat.sum())
        faces = faces[~flat]
    if options.remove_duplicate_faces and len(faces):
        _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
        report.duplicate_faces = len(faces) - len(first)
        faces = faces[np.sort(first)]
    if options.split_non_manifold and len(faces):
        (vertices, faces, report.non_manifold_edges, report.non_manifold_vertices,
         report.vertex_copies_added) = split_non_manifold(vertices, faces)
    faces, report.islands_removed, report.island_faces_removed = remove_small_islands(
        vertices, faces, options.min_island_faces, options.min_island_area_fraction)
    if options.remove_unused_vertices:
        before = len(vertices)
        vertices, faces, _ = topology.remove_unused_vertices(vertices, faces)
        report.unused_vertices_removed = before - len(vertices)
    return vertices, faces, report


def source_vertices(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """For each vertex of ``after`` (a cleaned mesh's), a vertex of ``before`` at exactly the same
    position: cleanup merges onto a surviving vertex and splits by copying, so every position is
    an old one. (k,) indices into ``before``."""
    keys = np.vstack([before, after])
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    first = np.full(inverse.max() + 1 if len(inverse) else 0, -1, np.int64)
    first[inverse[:len(before)][::-1]] = np.arange(len(before))[::-1]
    return first[inverse[len(before):]]
