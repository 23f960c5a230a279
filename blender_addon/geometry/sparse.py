"""Small sparse linear algebra with numpy only (Blender ships no scipy).

Matrices are never formed: operators are products of graph Laplacians applied through
``np.bincount`` over directed edge index arrays, and systems are solved by preconditioned
conjugate gradients on all three coordinates at once.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(kw_only=True)
class GraphLaplacian:
    """Uniform (umbrella) graph Laplacian K = W - D of an undirected graph on n nodes.

    rows, cols : (2e,) both directions of every edge.
    """

    n: int
    rows: np.ndarray
    cols: np.ndarray

    @classmethod
    def from_edges(cls, n: int, edges: np.ndarray) -> "GraphLaplacian":
        edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        return cls(n=n, rows=np.concatenate([edges[:, 0], edges[:, 1]]),
                   cols=np.concatenate([edges[:, 1], edges[:, 0]]))

    @property
    def degree(self) -> np.ndarray:
        return np.bincount(self.rows, minlength=self.n).astype(np.float64)

    def neighbour_sum(self, x: np.ndarray) -> np.ndarray:
        """(n, c) -> (n, c): sum of each node's neighbours' values."""
        x = x.reshape(self.n, -1)
        out = np.empty_like(x)
        for c in range(x.shape[1]):
            out[:, c] = np.bincount(self.rows, weights=x[self.cols, c], minlength=self.n)
        return out

    def apply(self, x: np.ndarray) -> np.ndarray:
        """K x = sum of neighbours - degree * x."""
        x = x.reshape(self.n, -1)
        return self.neighbour_sum(x) - self.degree[:, None] * x

    def umbrella(self, x: np.ndarray) -> np.ndarray:
        """D^-1 K x: the vector from each node to the mean of its neighbours (0 for isolated nodes)."""
        deg = self.degree
        return self.apply(x) / np.maximum(deg, 1)[:, None]


def conjugate_gradient(matvec: Callable[[np.ndarray], np.ndarray], b: np.ndarray, x0: np.ndarray | None = None,
                       inverse_diagonal: np.ndarray | None = None, tol: float = 1e-10,
                       max_iterations: int = 5000) -> tuple[np.ndarray, int]:
    """Solve A x = b for a symmetric positive definite A, column by column in parallel.

    b : (n, c). Stops when every column's residual is below tol * |b_column|.
    Returns (x, iterations used).
    """
    b = np.asarray(b, dtype=np.float64).reshape(len(b), -1)
    x = np.zeros_like(b) if x0 is None else np.array(x0, dtype=np.float64).reshape(b.shape)
    if len(b) == 0:
        return x, 0
    m_inv = np.ones(len(b)) if inverse_diagonal is None else inverse_diagonal
    r = b - matvec(x)
    z = m_inv[:, None] * r
    p = z.copy()
    rz = np.einsum("ij,ij->j", r, z)
    goal = tol * np.maximum(np.linalg.norm(b, axis=0), 1e-300)
    for it in range(max_iterations):
        if np.all(np.linalg.norm(r, axis=0) <= goal):
            return x, it
        ap = matvec(p)
        pap = np.einsum("ij,ij->j", p, ap)
        alpha = np.where(pap > 0, rz / np.where(pap > 0, pap, 1), 0.0)
        x += alpha * p
        r -= alpha * ap
        z = m_inv[:, None] * r
        rz_new = np.einsum("ij,ij->j", r, z)
        beta = np.where(rz > 0, rz_new / np.where(rz > 0, rz, 1), 0.0)
        p = z + beta * p
        rz = rz_new
    return x, max_iterations
