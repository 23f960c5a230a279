"""Mesh quantities the bake needs: normals and edge adjacency, vectorised."""
from __future__ import annotations

import numpy as np


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m,3) area-weighted (unnormalised) triangle normals: cross product of two edges."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    return np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(n,3) unit vertex normals: area-weighted mean of the adjacent triangles' normals."""
    fn = face_normals(vertices, faces)
    f = np.asarray(faces, dtype=np.int64)
    n = len(vertices)
    acc = np.zeros((n, 3))
    for k in range(3):
        for axis in range(3):
            acc[:, axis] += np.bincount(f[:, k], weights=fn[:, axis], minlength=n)
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    return np.divide(acc, length, out=np.zeros_like(acc), where=length > 0)


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """(e,2) undirected edges of a triangle mesh, each once, smaller index first."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    n = int(f.max()) + 1 if f.size else 1
    key = np.unique(e[:, 0] * n + e[:, 1])  # 1-D unique is much faster than unique(axis=0)
    return np.stack([key // n, key % n], axis=1)


INTERPOLATE_CHUNK = 65536  # points per pass: the gathered (chunk,3,c) corner values stay in cache


def interpolate(values: np.ndarray, faces: np.ndarray, triangle: np.ndarray, bary: np.ndarray,
                dtype=np.float32) -> np.ndarray:
    """Per-vertex values (n,c) at points given by triangle (k,) and barycentrics (k,3) -> (k,c)."""
    # One gather per point from a per-triangle table (m,3,c), then one einsum: about 5x faster
    # than gathering corner indices and then three vertex rows per point. Millions of points (an
    # atlas's texels) go in chunks, each point's sum the same, so the gathered corners are not
    # streamed through memory.
    values = np.asarray(values, dtype=dtype)
    table = values[np.asarray(faces)]
    triangle, bary = np.asarray(triangle), np.asarray(bary, dtype=dtype)
    out = np.empty((len(triangle),) + values.shape[1:], dtype)
    for s in range(0, len(triangle), INTERPOLATE_CHUNK):
        e = s + INTERPOLATE_CHUNK
        np.einsum("kj,kjc->kc", bary[s:e], table[triangle[s:e]], out=out[s:e])
    return out
