"""Which of a fixed set of samples lie within a radius of any point of many clouds (mm), compiled.

The report's completeness waterfall asks this for a few hundred thousand ground-truth samples
against each stage's output: millions of depth-map points per matcher. A k-d tree per cloud
costs its build (sorting millions of points) every time; here the *samples* go into a uniform
grid once (cells at least one radius wide, so every sample within the radius of a point lies in
the 27 cells around the point's own cell) and each cloud is streamed through it, every point
marking the samples nearer than the radius, on every core. Marks are only ever set, so the
answer does not depend on the order the threads visit the points in. A sample counts when its
squared distance (the sum of the three squared differences, in axis order) is below the radius
squared: the test ``scipy.spatial.cKDTree.query(distance_upper_bound=r)`` makes, so the marks are
the same as that query's finite answers.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

MAX_CELLS = 1 << 24  # a sparse or huge sample box gets wider cells instead of a bigger table (64 MB)
CELL_SLACK = 1.0 + 1e-6  # cells a hair wider than the radius: rounding never moves a neighbour 2 cells off


@njit(cache=True)
def _cell_starts(keys, n_cells):
    """Counting sort of the samples by cell: (start (n_cells + 1,), order (n,)); int32 starts (fewer
    than 2^31 samples) keep the table at 4 bytes a cell."""
    count = np.zeros(n_cells + 1, np.int32)
    for k in keys:
        count[k + 1] += 1
    for c in range(n_cells):
        count[c + 1] += count[c]
    start = count.copy()
    order = np.empty(len(keys), np.int64)
    fill = count[:-1].copy()
    for i in range(len(keys)):
        order[fill[keys[i]]] = i
        fill[keys[i]] += 1
    return start, order


@njit(cache=True, parallel=True)
def _mark(points, lo, cell, dims, start, samples, r2, marked):
    nx, ny, nz = dims[0], dims[1], dims[2]
    for i in prange(len(points)):
        p0, p1, p2 = points[i, 0], points[i, 1], points[i, 2]
        f0, f1, f2 = (p0 - lo[0]) / cell, (p1 - lo[1]) / cell, (p2 - lo[2]) / cell
        # farther than one cell outside the grid (or not a number): no sample is within the radius
        if not (-1.0 <= f0 < nx + 1.0 and -1.0 <= f1 < ny + 1.0 and -1.0 <= f2 < nz + 1.0):
            continue
        c0, c1, c2 = int(np.floor(f0)), int(np.floor(f1)), int(np.floor(f2))
        for a in range(max(c0 - 1, 0), min(c0 + 2, nx)):
            for b in range(max(c1 - 1, 0), min(c1 + 2, ny)):
                row = (a * ny + b) * nz
                for c in range(max(c2 - 1, 0), min(c2 + 2, nz)):
                    for s in range(start[row + c], start[row + c + 1]):
                        if marked[s]:
                            continue
                        d0, d1, d2 = p0 - samples[s, 0], p1 - samples[s, 1], p2 - samples[s, 2]
                        if d0 * d0 + d1 * d1 + d2 * d2 < r2:
                            marked[s] = True


class SamplesWithin:
    """(M, 3) samples and a radius; :meth:`covered` says which lie within it of a cloud's points."""

    def __init__(self, samples: np.ndarray, radius: float):
        samples = np.ascontiguousarray(np.asarray(samples, dtype=np.float64).reshape(-1, 3))
        if not radius > 0:
            raise ValueError(f"radius {radius!r}: expected a positive number")
        self.radius = float(radius)
        self.n = len(samples)
        if self.n >= 2**31:
            raise ValueError(f"{self.n} samples: at most 2^31 - 1")
        lo = samples.min(axis=0) if self.n else np.zeros(3)
        extent = (samples.max(axis=0) - lo) if self.n else np.zeros(3)
        cell = self.radius * CELL_SLACK
        while np.prod(np.floor(extent / cell) + 1) > MAX_CELLS:
            cell *= 2.0
        dims = (np.floor(extent / cell) + 1).astype(np.int64)
        ijk = np.minimum(np.floor((samples - lo) / cell).astype(np.int64), dims - 1)
        keys = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        self.start, self.order = _cell_starts(keys, int(np.prod(dims)))
        self.samples = np.ascontiguousarray(samples[self.order])
        self.lo, self.cell, self.dims = lo, float(cell), dims

    def covered(self, points) -> np.ndarray:
        """(M,) bool: samples within the radius of a point of ``points``, an (N, 3) array or a list of
        them (their union)."""
        marked = np.zeros(self.n, bool)
        for piece in (points if isinstance(points, list) else [points]):
            piece = np.ascontiguousarray(np.asarray(piece, dtype=np.float64).reshape(-1, 3))
            if len(piece) and self.n:
                _mark(piece, self.lo, self.cell, self.dims, self.start, self.samples, self.radius**2, marked)
        out = np.empty(self.n, bool)
        out[self.order] = marked
        return out
