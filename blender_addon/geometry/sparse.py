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

    def __post_init__(self):
        self.degree = np.bincount(self.rows, minlength=self.n).astype(np.float64)

    def neighbour_sum(self, x: np.ndarray) -> np.ndarray:
        """(n, c) -> (n, c): sum of each node's neighbours' values."""
        x = x.reshape(self.n, -1)
        return np.stack([np.bincount(self.rows, weights=x[self.cols, c], minlength=self.n)
                         for c in range(x.shape[1])], axis=1)

    def apply(self, x: np.ndarray) -> np.ndarray:
        """K x = sum of neighbours - degree * x."""
        x = x.reshape(self.n, -1)
        return self.neighbour_sum(x) - self.degree[:, None] * x

    def umbrella(self, x: np.ndarray) -> np.ndarray:
        """D^-1 K x: the vector from each node to the mean of its neighbours (0 for isolated nodes)."""
        deg = self.degree
        return self.apply(x) / np.maximum(deg, 1)[:, None]


@dataclass(kw_only=True)
class CooMatrix:
    """A sparse (n_rows, n_cols) matrix as entries sorted by row, duplicates summed."""

    n_rows: int
    n_cols: int
    rows: np.ndarray
    cols: np.ndarray
    values: np.ndarray

    @classmethod
    def build(cls, rows, cols, values, shape: tuple[int, int]) -> "CooMatrix":
        rows, cols = np.asarray(rows, np.int64), np.asarray(cols, np.int64)
        keys = rows * np.int64(max(shape[1], 1)) + cols
        uniq, inverse = np.unique(keys, return_inverse=True)
        summed = np.bincount(inverse.ravel(), weights=np.asarray(values, np.float64), minlength=len(uniq))
        return cls(n_rows=shape[0], n_cols=shape[1], rows=uniq // max(shape[1], 1), cols=uniq % max(shape[1], 1),
                   values=summed)

    @classmethod
    def laplacian(cls, lap: "GraphLaplacian") -> "CooMatrix":
        """K = W - D of a graph Laplacian."""
        nodes = np.arange(lap.n)
        return cls.build(np.concatenate([lap.rows, nodes]), np.concatenate([lap.cols, nodes]),
                         np.concatenate([np.ones(len(lap.rows)), -lap.degree]), (lap.n, lap.n))

    def scale_rows(self, factor: np.ndarray) -> "CooMatrix":
        return CooMatrix(n_rows=self.n_rows, n_cols=self.n_cols, rows=self.rows, cols=self.cols,
                         values=self.values * factor[self.rows])

    def __matmul__(self, other: "CooMatrix") -> "CooMatrix":
        """Sparse product: every entry (i, j) meets every entry (j, l) of the other matrix."""
        start = np.searchsorted(other.rows, np.arange(other.n_rows))
        count = np.bincount(other.rows, minlength=other.n_rows)
        reps = count[self.cols]
        left = np.repeat(np.arange(len(self.rows)), reps)
        offset = np.arange(int(reps.sum())) - np.repeat(np.cumsum(reps) - reps, reps)
        right = start[self.cols][left] + offset
        return CooMatrix.build(self.rows[left], other.cols[right], self.values[left] * other.values[right],
                               (self.n_rows, other.n_cols))

    def select(self, row_index: np.ndarray, col_index: np.ndarray) -> "CooMatrix":
        """The submatrix on the given rows and columns (each a sorted index array)."""
        row_map = np.full(self.n_rows, -1, np.int64)
        row_map[row_index] = np.arange(len(row_index))
        col_map = np.full(self.n_cols, -1, np.int64)
        col_map[col_index] = np.arange(len(col_index))
        keep = (row_map[self.rows] >= 0) & (col_map[self.cols] >= 0)
        return CooMatrix(n_rows=len(row_index), n_cols=len(col_index), rows=row_map[self.rows[keep]],
                         cols=col_map[self.cols[keep]], values=self.values[keep])

    def diagonal(self) -> np.ndarray:
        on = self.rows == self.cols
        return np.bincount(self.rows[on], weights=self.values[on], minlength=min(self.n_rows, self.n_cols))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Matrix-vector product for (n_cols, c) -> (n_rows, c)."""
        x = x.reshape(self.n_cols, -1)
        # per-column bincount beats np.add.reduceat over (nnz, c) rows by a wide margin
        return np.stack([np.bincount(self.rows, weights=self.values * x[self.cols, c], minlength=self.n_rows)
                         for c in range(x.shape[1])], axis=1)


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
