"""Edge, adjacency and component bookkeeping for triangle meshes, as flat numpy arrays.

Everything here works on (m, 3) integer faces and never loops over vertices or faces in
Python, so it scales to scan-sized meshes inside Blender (numpy only).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def as_faces(faces) -> np.ndarray:
    """faces : (m, 3) int -> contiguous int64 copy (an empty input becomes shape (0, 3))."""
    faces = np.asarray(faces)
    if faces.size == 0:
        return np.zeros((0, 3), np.int64)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"faces.shape={faces.shape} but expected (m, 3) triangles")
    return np.array(faces, dtype=np.int64, order="C")


def check_indices(faces: np.ndarray, n_vertices: int) -> None:
    """ValueError unless every face index names one of the n_vertices vertices."""
    if len(faces) and (faces.min() < 0 or faces.max() >= n_vertices):
        raise ValueError(f"faces hold vertex indices {faces.min()}..{faces.max()} but expected 0..{n_vertices - 1}")


def as_vertices(vertices) -> np.ndarray:
    """vertices : (n, 3) float -> float64 copy."""
    vertices = np.array(vertices, dtype=np.float64)
    if vertices.size == 0:
        return np.zeros((0, 3))
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"vertices.shape={vertices.shape} but expected (n, 3)")
    return vertices


def as_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Checked float64 (n, 3) vertices and int64 (m, 3) faces, both fresh copies."""
    vertices, faces = as_vertices(vertices), as_faces(faces)
    check_indices(faces, len(vertices))
    return vertices, faces


def half_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Directed edges of every face corner: (3m,) start and end vertex; half-edge h lies in face h // 3."""
    return faces.ravel(), faces[:, [1, 2, 0]].ravel()


def edge_keys(a: np.ndarray, b: np.ndarray, n_vertices: int) -> np.ndarray:
    """One int64 key per undirected edge {a, b}."""
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    return lo.astype(np.int64) * np.int64(max(n_vertices, 1)) + hi


def directed_keys(a: np.ndarray, b: np.ndarray, n_vertices: int) -> np.ndarray:
    return a.astype(np.int64) * np.int64(max(n_vertices, 1)) + b


def edge_face_counts(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Per half-edge: key of its undirected edge and how many face corners share that edge."""
    a, b = half_edges(faces)
    keys = edge_keys(a, b, n_vertices)
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    return keys, counts[inverse.ravel()]


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """(e, 2) undirected edges of the faces, each once, lower index first, sorted."""
    if len(faces) == 0:
        return np.zeros((0, 2), np.int64)
    a, b = half_edges(faces)
    n = int(faces.max()) + 1
    keys = np.unique(edge_keys(a, b, n))
    return np.stack([keys // n, keys % n], axis=1)


def connected_components(n: int, pairs: np.ndarray) -> np.ndarray:
    """(n,) label per node (smallest node index of its component) for (k, 2) node pairs.

    Hook-and-shortcut (a parallel union-find): every round hooks each pair's larger root onto the
    smaller one and then compresses paths by pointer jumping, so the number of rounds grows with the
    logarithm of the component size rather than its diameter.
    """
    label = np.arange(n, dtype=np.int64)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if n == 0 or len(pairs) == 0:
        return label
    u, v = pairs[:, 0], pairs[:, 1]
    while True:
        ru, rv = label[u], label[v]
        differ = ru != rv
        if not differ.any():
            return label
        ru, rv = ru[differ], rv[differ]
        u, v = u[differ], v[differ]
        np.minimum.at(label, np.maximum(ru, rv), np.minimum(ru, rv))
        while True:
            jumped = label[label]
            if np.array_equal(jumped, label):
                break
            label = jumped


def face_components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(m,) component label per face, faces joined when they share a vertex."""
    m = len(faces)
    if m == 0:
        return np.zeros(0, np.int64)
    # joining each face to its corners' vertices links faces through shared vertices
    nodes = np.concatenate([np.repeat(np.arange(m), 3)[:, None], m + faces.reshape(-1, 1)], axis=1)
    return connected_components(m + n_vertices, nodes)[:m]


def vertex_neighbours(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges as two directed arrays (i, j) covering both directions."""
    e = unique_edges(faces)
    return np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]])


def face_normals(vertices: np.ndarray, faces: np.ndarray, unit: bool = True) -> np.ndarray:
    """(m, 3) face normals (twice the area long when unit is False)."""
    v = vertices[faces]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    if unit:
        length = np.linalg.norm(n, axis=1, keepdims=True)
        n = n / np.maximum(length, 1e-300)
    return n


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(face_normals(vertices, faces, unit=False), axis=1)


def corner_angles(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m, 3) interior angle of every triangle corner (at faces[:, k]), degrees."""
    v = vertices[faces]
    out = np.empty(np.shape(faces), dtype=np.float64)
    for k in range(3):
        p, q = v[:, (k + 1) % 3] - v[:, k], v[:, (k + 2) % 3] - v[:, k]
        cos = np.einsum("ij,ij->i", p, q) / np.maximum(np.linalg.norm(p, axis=1) * np.linalg.norm(q, axis=1), 1e-300)
        out[:, k] = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    return out


def triangle_min_angles(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m,) smallest interior angle per triangle, degrees."""
    return corner_angles(vertices, faces).min(axis=1)


def remove_unused_vertices(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drop vertices no face uses: (vertices, faces, (n_old,) new index or -1)."""
    used = np.zeros(len(vertices), bool)
    used[faces.ravel()] = True
    remap = np.full(len(vertices), -1, np.int64)
    remap[used] = np.arange(int(used.sum()))
    return vertices[used], remap[faces], remap


@dataclass(frozen=True)
class EdgeGroups:
    """Half-edges grouped by undirected edge.

    keys : (3m,) edge key per half-edge; order : half-edges sorted by key; first : (e,) position
    in ``order`` where each edge's run starts; size : (e,) faces per edge.
    """

    keys: np.ndarray
    order: np.ndarray
    first: np.ndarray
    size: np.ndarray

    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """(h1, h2) half-edges of the edges used by exactly two faces."""
        j = self.first[self.size == 2]
        return self.order[j], self.order[j + 1]


def edge_groups(faces: np.ndarray, n_vertices: int) -> EdgeGroups:
    a, b = half_edges(faces)
    keys = edge_keys(a, b, n_vertices)
    order = np.argsort(keys, kind="stable")
    sk = keys[order]
    first = np.nonzero(np.r_[True, sk[1:] != sk[:-1]])[0] if len(sk) else np.zeros(0, np.int64)
    size = np.diff(np.r_[first, len(sk)])
    return EdgeGroups(keys=keys, order=order, first=first, size=size)


def corner_fans(faces: np.ndarray, n_vertices: int, extra_joins: np.ndarray | None = None) -> np.ndarray:
    """(3m,) fan label per face corner: corners of one vertex joined across manifold edges.

    Two corners of vertex v (in faces f and g) share a fan when f and g meet along an edge
    {v, w} used by exactly those two faces. A vertex whose corners fall into several fans is a
    non-manifold (bow-tie) vertex, and an edge used by three or more faces never joins fans.
    extra_joins : (k, 2) half-edge pairs joined as well (e.g. the chosen pair of faces at an
    edge with more than two). Labels are corner indices (face * 3 + corner) of the fan's first
    corner.
    """
    m = len(faces)
    a, _ = half_edges(faces)
    # manifold edges: exactly two half-edges; h1 and h2 are their positions in the corner array
    h1, h2 = edge_groups(faces, n_vertices).pairs()
    if extra_joins is not None and len(extra_joins):
        h1 = np.concatenate([h1, extra_joins[:, 0]])
        h2 = np.concatenate([h2, extra_joins[:, 1]])
    # half-edge h = corner h (start vertex a[h]); its end vertex is corner 3*(h//3) + (h%3+1)%3
    nxt = lambda h: 3 * (h // 3) + (h % 3 + 1) % 3  # noqa: E731
    # for each vertex of the shared edge, the corner of that vertex in each face
    c1_start, c1_end = h1, nxt(h1)
    same = a[h1] == a[h2]  # both faces traverse the edge in the same direction (inconsistent orientation)
    c2_for_start = np.where(same, h2, nxt(h2))
    c2_for_end = np.where(same, nxt(h2), h2)
    pairs = np.concatenate([np.stack([c1_start, c2_for_start], 1), np.stack([c1_end, c2_for_end], 1)])
    return connected_components(3 * m, pairs)
