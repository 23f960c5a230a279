"""Exact distances from points to a triangle mesh (mm).

Every triangle carries its own barycentric grid of samples, so each point of a triangle lies
within ``cover`` of one of that triangle's samples. For a query point, the nearest sample at
distance d bounds the answer; every triangle closer than d has a sample within d + cover, so
a ball query of that radius yields a candidate set that provably contains the nearest
triangle, and the exact closest point on each candidate gives the exact distance.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    v = np.asarray(vertices, dtype=np.float64)[faces]
    return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)


def sample_surface(vertices: np.ndarray, faces: np.ndarray, spacing_mm: float, seed: int = 0):
    """Area-uniform random samples about ``spacing_mm`` apart: ((N, 3) points, (N,) face index)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    areas = triangle_areas(vertices, faces)
    n = max(int(np.ceil(areas.sum() / spacing_mm**2)), 1)
    rng = np.random.default_rng(seed)
    tri = rng.choice(len(faces), n, p=areas / areas.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    a, b, c = (vertices[faces[tri, k]] for k in range(3))
    return a + u[:, None] * (b - a) + v[:, None] * (c - a), tri


def grid_samples(vertices: np.ndarray, faces: np.ndarray, spacing_mm: float):
    """Barycentric grid samples per triangle: ((N, 3) points, (N,) face, covering radius mm)."""
    v = np.asarray(vertices, dtype=np.float64)[faces]
    longest = np.max(np.linalg.norm(v[:, [1, 2, 0]] - v, axis=2), axis=1)
    subdiv = np.maximum(1, np.ceil(longest / spacing_mm)).astype(np.int64)
    points, owner = [], []
    for n in np.unique(subdiv):
        sel = np.nonzero(subdiv == n)[0]
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        bu, bv = i[keep] / n, j[keep] / n
        tri = v[sel]
        pts = tri[:, None, 0] + bu[None, :, None] * (tri[:, None, 1] - tri[:, None, 0]) \
            + bv[None, :, None] * (tri[:, None, 2] - tri[:, None, 0])
        points.append(pts.reshape(-1, 3))
        owner.append(np.repeat(sel, len(bu)))
    # any point of a sub-triangle is within its longest edge of one of its corners
    cover = float(np.max(longest / subdiv))
    return np.concatenate(points), np.concatenate(owner), cover


def closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest points on triangles (a, b, c) to points p, all (N, 3) (Voronoi regions of the triangle)."""
    ab, ac = b - a, c - a
    d1, d2 = np.einsum("ij,ij->i", ab, p - a), np.einsum("ij,ij->i", ac, p - a)
    d3, d4 = np.einsum("ij,ij->i", ab, p - b), np.einsum("ij,ij->i", ac, p - b)
    d5, d6 = np.einsum("ij,ij->i", ab, p - c), np.einsum("ij,ij->i", ac, p - c)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        out = a + ab * (vb / denom)[:, None] + ac * (vc / denom)[:, None]  # inside the face
        edge_bc = b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[:, None]
        edge_ac = a + ac * (d2 / (d2 - d6))[:, None]
        edge_ab = a + ab * (d1 / (d1 - d3))[:, None]
    # the regions are disjoint; later assignments take precedence only where tests overlap at boundaries
    regions = [
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), edge_bc),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), edge_ac),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), edge_ab),
        ((d6 >= 0) & (d5 <= d6), c),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d1 <= 0) & (d2 <= 0), a),
    ]
    for mask, value in regions:
        out = np.where(mask[:, None], value, out)
    return out


class MeshDistance:
    """Point-to-surface distances to one mesh; build once, query many times."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, spacing_mm: float | None = None):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        if spacing_mm is None:
            edges = np.linalg.norm(self.vertices[self.faces[:, [1, 2, 0]]] - self.vertices[self.faces], axis=2)
            spacing_mm = float(np.median(edges)) / 3
        self.samples, self.owner, self.cover = grid_samples(self.vertices, self.faces, spacing_mm)
        self.tree = cKDTree(self.samples)

    def _exact(self, p: np.ndarray, point_idx: np.ndarray, face_idx: np.ndarray, n: int) -> np.ndarray:
        f = self.faces[face_idx]
        q = closest_on_triangles(p[point_idx], self.vertices[f[:, 0]], self.vertices[f[:, 1]], self.vertices[f[:, 2]])
        best = np.full(n, np.inf)
        np.minimum.at(best, point_idx, np.linalg.norm(p[point_idx] - q, axis=1))
        return best

    def query(self, points: np.ndarray, chunk: int = 100_000, k: int = 16) -> np.ndarray:
        """(N, 3) points -> (N,) exact distance to the surface, mm."""
        points = np.asarray(points, dtype=np.float64)
        out = np.empty(len(points))
        k = min(k, len(self.samples))
        for s in range(0, len(points), chunk):
            p = points[s:s + chunk]
            dist, idx = self.tree.query(p, k=k)
            dist, idx = dist.reshape(len(p), k), idx.reshape(len(p), k)
            best = self._exact(p, np.repeat(np.arange(len(p)), k), self.owner[idx.ravel()], len(p))
            # complete when every sample within best + cover was among the k nearest
            doubtful = np.nonzero(dist[:, -1] < best + self.cover)[0]
            if len(doubtful):
                lists = self.tree.query_ball_point(p[doubtful], best[doubtful] + self.cover + 1e-9, return_sorted=False)
                counts = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
                samples = np.fromiter((i for x in lists for i in x), dtype=np.int64, count=int(counts.sum()))
                local = np.repeat(np.arange(len(doubtful)), counts)
                pairs = np.unique(np.stack([local, self.owner[samples]], axis=1), axis=0)
                best[doubtful] = np.minimum(best[doubtful], self._exact(p[doubtful], pairs[:, 0], pairs[:, 1], len(doubtful)))
            out[s:s + chunk] = best
        return out
