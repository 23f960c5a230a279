"""Mesh topology: edges, connected parts, manifold checks and the small repairs trimming needs."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


def edge_table(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(unique undirected edges (E, 2), faces per edge (E,), edge of each face side (F, 3))."""
    sides = np.sort(np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=1).reshape(-1, 2), axis=1)
    base = int(faces.max()) + 1 if len(faces) else 1
    keys, inverse, counts = np.unique(sides[:, 0].astype(np.int64) * base + sides[:, 1], return_inverse=True,
                                      return_counts=True)  # 1-D keys: far faster than unique rows
    edges = np.stack([keys // base, keys % base], axis=1)
    return edges, counts, inverse.reshape(-1, 3)


def face_components(faces: np.ndarray, num_vertices: int) -> np.ndarray:
    """(F,) label of the connected part (faces sharing a vertex) each face belongs to."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if len(faces) == 0:
        return np.zeros(0, dtype=np.int64)
    rows = np.concatenate([faces[:, 0], faces[:, 1]])
    cols = np.concatenate([faces[:, 1], faces[:, 2]])
    graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(num_vertices, num_vertices))
    _, labels = connected_components(graph, directed=False)
    return labels[faces[:, 0]]


def remove_small_parts(faces: np.ndarray, num_vertices: int, min_share: float) -> np.ndarray:
    """Faces of the parts holding at least ``min_share`` of the largest part's faces."""
    if len(faces) == 0:
        return faces
    labels = face_components(faces, num_vertices)
    sizes = np.bincount(labels)
    return faces[sizes[labels] >= min_share * sizes.max()]


def clean_faces(faces: np.ndarray) -> np.ndarray:
    """Without faces that repeat a vertex or repeat another face."""
    f = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])]
    s = np.sort(f, axis=1).astype(np.int64)
    base = int(f.max()) + 1 if len(f) else 1
    if base < 2_000_000:  # the key fits in int64
        _, first = np.unique((s[:, 0] * base + s[:, 1]) * base + s[:, 2], return_index=True)
    else:
        _, first = np.unique(s, axis=0, return_index=True)
    return f[np.sort(first)]


def nonmanifold(faces: np.ndarray, num_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """(bool per face on an edge shared by more than two faces, bool per vertex where open fans meet).

    A vertex whose faces form one fan has at most two boundary edges; more means two or
    more fans touch at that vertex only (a "bowtie"), which trimming a surface can create.
    """
    edges, counts, face_edges = edge_table(faces)
    bad_faces = np.any(counts[face_edges] > 2, axis=1)
    boundary = edges[counts == 1]
    per_vertex = np.bincount(boundary.ravel(), minlength=num_vertices)
    return bad_faces, per_vertex > 2


def make_manifold(faces: np.ndarray, num_vertices: int, max_rounds: int = 10) -> tuple[np.ndarray, int]:
    """Drop faces on non-manifold edges and around bowtie vertices until none is left.

    Returns (faces, number of faces removed). Each round only touches the faces at the
    offending vertices, so the surface loses a few triangles at the trimmed border, never more.
    """
    start = len(faces)
    for _ in range(max_rounds):
        bad_faces, bad_vertices = nonmanifold(faces, num_vertices)
        drop = bad_faces | np.any(bad_vertices[faces], axis=1)
        if not drop.any():
            break
        faces = faces[~drop]
    return faces, start - len(faces)


def compact(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drop unreferenced vertices: (vertices, faces renumbered, old index of each kept vertex)."""
    used = np.unique(faces)
    remap = np.full(len(vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return vertices[used], remap[faces], used


@dataclass(frozen=True)
class TopologyReport:
    vertices: int
    faces: int
    parts: int
    boundary_edges: int
    nonmanifold_edges: int
    nonmanifold_vertices: int
    euler_characteristic: int

    @property
    def manifold(self) -> bool:
        return self.nonmanifold_edges == 0 and self.nonmanifold_vertices == 0

    def to_dict(self) -> dict:
        return asdict(self) | {"manifold": self.manifold}


def check_topology(vertices: np.ndarray, faces: np.ndarray) -> TopologyReport:
    edges, counts, _ = edge_table(faces) if len(faces) else (np.zeros((0, 2)), np.zeros(0), None)
    bad_faces, bad_vertices = nonmanifold(faces, len(vertices)) if len(faces) else (np.zeros(0, bool), np.zeros(0, bool))
    parts = len(np.unique(face_components(faces, len(vertices)))) if len(faces) else 0
    return TopologyReport(vertices=len(vertices), faces=len(faces), parts=parts, boundary_edges=int((counts == 1).sum()),
                          nonmanifold_edges=int((counts > 2).sum()), nonmanifold_vertices=int(bad_vertices.sum()),
                          euler_characteristic=int(len(np.unique(faces)) - len(edges) + len(faces)) if len(faces) else 0)


def subdivide_midpoints(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each triangle split into four at its edge midpoints (shared edges share the midpoint).

    Uniform, so no T-junction appears and a manifold mesh stays manifold; the winding is kept.
    """
    edges, _, face_edges = edge_table(faces)
    mid = len(vertices) + face_edges  # (F, 3): midpoints of sides 0-1, 1-2, 2-0
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    m01, m12, m20 = mid[:, 0], mid[:, 1], mid[:, 2]
    new_faces = np.concatenate([np.stack([a, m01, m20], 1), np.stack([b, m12, m01], 1), np.stack([c, m20, m12], 1),
                                np.stack([m01, m12, m20], 1)])
    new_vertices = np.vstack([vertices, 0.5 * (vertices[edges[:, 0]] + vertices[edges[:, 1]])])
    return new_vertices, new_faces
