"""Exact nearest-point distances from many queries to one point cloud (mm), compiled.

Completeness scores ask, for millions of ground-truth samples, how far the nearest reconstructed
point is. A k-d tree visited in the samples' random order spends most of its time waiting for
memory; here the cloud goes into the same linear BVH as the mesh distance (points sorted along a
Morton curve, nodes split where their codes differ) and the queries are visited in Morton order
too, so neighbouring queries walk the same nodes, on every core. The search is exact: a box's
distance is a lower bound for every point in it and only boxes nearer than the best point so far
are opened. Distances are the same sums of squares a k-d tree takes, so the results agree exactly.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from .distance import STACK, box_d2, build_tree, morton_codes

LEAF_POINTS = 8


@njit(cache=True, parallel=True)
def _nearest(queries, order, start, end, left, bmin, bmax, pts, bound2, out_d2, out_i):
    n = len(order)
    block = 256
    for b in prange((n + block - 1) // block):
        stack = np.empty(STACK, np.int64)
        lower = np.empty(STACK)
        last = -1
        for k in range(b * block, min(n, (b + 1) * block)):
            i = order[k]
            q0, q1, q2 = queries[i, 0], queries[i, 1], queries[i, 2]
            best, best_j = bound2, -1
            if last >= 0:  # the previous query's answer is near: a tight first bound prunes most boxes
                d0, d1, d2 = q0 - pts[last, 0], q1 - pts[last, 1], q2 - pts[last, 2]
                d = d0 * d0 + d1 * d1 + d2 * d2
                if d < best:
                    best, best_j = d, last
            stack[0], lower[0] = 0, box_d2(q0, q1, q2, bmin, bmax, 0)
            top = 1
            while top:
                top -= 1
                if lower[top] >= best:
                    continue
                node = stack[top]
                c = left[node]
                if c < 0:
                    for j in range(start[node], end[node]):
                        d0, d1, d2 = q0 - pts[j, 0], q1 - pts[j, 1], q2 - pts[j, 2]
                        d = d0 * d0 + d1 * d1 + d2 * d2
                        if d < best:
                            best, best_j = d, j
                    continue
                dl = box_d2(q0, q1, q2, bmin, bmax, c)
                dr = box_d2(q0, q1, q2, bmin, bmax, c + 1)
                # the farther child goes on the stack first, so the nearer one is opened first
                if dl <= dr:
                    if dr < best:
                        stack[top], lower[top] = c + 1, dr
                        top += 1
                    if dl < best:
                        stack[top], lower[top] = c, dl
                        top += 1
                else:
                    if dl < best:
                        stack[top], lower[top] = c, dl
                        top += 1
                    if dr < best:
                        stack[top], lower[top] = c + 1, dr
                        top += 1
            out_d2[i] = best
            out_i[i] = best_j
            if best_j >= 0:
                last = best_j


class NearestPoints:
    """Exact Euclidean nearest neighbours in a fixed (N, 3) cloud; build once, query many times."""

    def __init__(self, points: np.ndarray):
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(points) == 0:
            raise ValueError("an empty cloud has no nearest point")
        self.lo, self.hi = points.min(axis=0), points.max(axis=0)
        codes = morton_codes(points, self.lo, self.hi)
        self.order = np.argsort(codes, kind="stable")
        self.points = np.ascontiguousarray(points[self.order])
        self.tree = build_tree(codes[self.order], self.points, self.points, LEAF_POINTS)

    def query(self, queries: np.ndarray, *, upper_bound: float = np.inf):
        """(M, 3) queries -> ((M,) distance to the nearest cloud point, (M,) its index). Where no point
        lies nearer than ``upper_bound`` the distance is inf and the index -1 (as scipy's k-d tree)."""
        queries = np.ascontiguousarray(np.asarray(queries, dtype=np.float64).reshape(-1, 3))
        d2 = np.empty(len(queries))
        idx = np.empty(len(queries), np.int64)
        if len(queries):
            visit = np.argsort(morton_codes(queries, self.lo, self.hi), kind="stable")
            _nearest(queries, visit, *self.tree, self.points, float(upper_bound) ** 2, d2, idx)
        found = idx >= 0
        return np.where(found, np.sqrt(d2), np.inf), np.where(found, self.order[np.maximum(idx, 0)], -1)
