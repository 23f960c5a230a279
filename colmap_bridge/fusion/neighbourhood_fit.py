"""Compiled per-point fits over k-nearest-neighbour lists (cleanup's hot loops): the plane normal of
a neighbourhood and the quadric height above the point. One point per iteration, no (N, k, 6) arrays:
numpy's batched form of the same maths spent most of its time building and reading those."""
from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def _normal(xyz, row):
    """Unit direction of least spread of the points xyz[row] (eigenvector of the smallest eigenvalue)."""
    k = row.shape[0]
    m0 = m1 = m2 = 0.0
    for j in range(k):
        p = row[j]
        m0 += xyz[p, 0]
        m1 += xyz[p, 1]
        m2 += xyz[p, 2]
    m0 /= k
    m1 /= k
    m2 /= k
    c00 = c01 = c02 = c11 = c12 = c22 = 0.0
    for j in range(k):
        p = row[j]
        a, b, d = xyz[p, 0] - m0, xyz[p, 1] - m1, xyz[p, 2] - m2
        c00 += a * a
        c01 += a * b
        c02 += a * d
        c11 += b * b
        c12 += b * d
        c22 += d * d
    return _smallest_eigenvector(c00, c01, c02, c11, c12, c22)


@njit(cache=True, inline="always")
def _smallest_eigenvector(a00, a01, a02, a11, a12, a22):
    """Unit eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix, in closed form (the
    trigonometric solution of the characteristic cubic, then the largest cross product of two rows of
    A - lambda I): a LAPACK call per point cost more than the whole fit."""
    scale = max(abs(a00), abs(a01), abs(a02), abs(a11), abs(a12), abs(a22))
    if scale == 0.0:
        return 0.0, 0.0, 1.0
    a00, a01, a02, a11, a12, a22 = a00 / scale, a01 / scale, a02 / scale, a11 / scale, a12 / scale, a22 / scale
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = (b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)) / 6.0
    if p2 <= 0.0:
        return 0.0, 0.0, 1.0
    p = np.sqrt(p2)
    det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02))
    r = min(1.0, max(-1.0, det / (2.0 * p2 * p)))
    lam = q + 2.0 * p * np.cos(np.arccos(r) / 3.0 + 2.0 * np.pi / 3.0)  # the smallest root
    r0 = (a00 - lam, a01, a02)
    r1 = (a01, a11 - lam, a12)
    r2 = (a02, a12, a22 - lam)
    best = -1.0
    x0 = x1 = x2 = 0.0
    for ra, rb in ((r0, r1), (r0, r2), (r1, r2)):
        c0 = ra[1] * rb[2] - ra[2] * rb[1]
        c1 = ra[2] * rb[0] - ra[0] * rb[2]
        c2 = ra[0] * rb[1] - ra[1] * rb[0]
        m = c0 * c0 + c1 * c1 + c2 * c2
        if m > best:
            best, x0, x1, x2 = m, c0, c1, c2
    if best <= 0.0:
        return 0.0, 0.0, 1.0
    m = np.sqrt(best)
    return x0 / m, x1 / m, x2 / m


@njit(cache=True, parallel=True)
def plane_normals_of(xyz: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(N, 3) unit normals of the planes through the neighbour rows ``idx`` (N, k) of ``xyz``."""
    out = np.empty((idx.shape[0], 3))
    for i in prange(idx.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = _normal(xyz, idx[i])
    return out


@njit(cache=True, parallel=True)
def quadric_heights_of(xyz: np.ndarray, points: np.ndarray, idx: np.ndarray):
    """Per query point: the height (along the neighbours' plane normal) of the least-squares quadric
    z = c0 + c1 u + c2 v + c3 u² + c4 uv + c5 v² through its neighbour row ``idx[i]`` of ``xyz``, in the
    plane's frame centred on the point; and that normal. (heights (N,), normals (N, 3))."""
    n_pts, k = idx.shape
    height = np.empty(n_pts)
    normals = np.empty((n_pts, 3))
    for i in prange(n_pts):
        row = idx[i]
        n0, n1, n2 = _normal(xyz, row)
        # a tangent frame: any vector not along the normal, crossed with it
        if abs(n0) < 0.9:
            h0, h1, h2 = 1.0, 0.0, 0.0
        else:
            h0, h1, h2 = 0.0, 1.0, 0.0
        a0, a1, a2 = n1 * h2 - n2 * h1, n2 * h0 - n0 * h2, n0 * h1 - n1 * h0
        norm = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        a0, a1, a2 = a0 / norm, a1 / norm, a2 / norm
        b0, b1, b2 = n1 * a2 - n2 * a1, n2 * a0 - n0 * a2, n0 * a1 - n1 * a0
        u = np.empty(k)
        v = np.empty(k)
        h = np.empty(k)
        spread = 0.0
        for j in range(k):
            p = row[j]
            r0, r1, r2 = xyz[p, 0] - points[i, 0], xyz[p, 1] - points[i, 1], xyz[p, 2] - points[i, 2]
            u[j] = r0 * a0 + r1 * a1 + r2 * a2
            v[j] = r0 * b0 + r1 * b1 + r2 * b2
            h[j] = r0 * n0 + r1 * n1 + r2 * n2
            spread += u[j] * u[j] + v[j] * v[j]
        scale = np.sqrt(spread / k) + 1e-9  # conditioning of the normal equations
        ata = np.zeros((6, 6))
        ath = np.zeros(6)
        t = np.empty(6)
        for j in range(k):
            uu, vv = u[j] / scale, v[j] / scale
            t[0], t[1], t[2], t[3], t[4], t[5] = 1.0, uu, vv, uu * uu, uu * vv, vv * vv
            for r in range(6):
                ath[r] += t[r] * h[j]
                for s in range(r, 6):
                    ata[r, s] += t[r] * t[s]
        for r in range(6):
            ata[r, r] += 1e-6
        height[i] = _cholesky_solve_first(ata, ath)
        normals[i, 0], normals[i, 1], normals[i, 2] = n0, n1, n2
    return height, normals


@njit(cache=True, inline="always")
def _cholesky_solve_first(a, b):
    """x[0] of a x = b for a symmetric positive definite (its upper triangle is read), by Cholesky."""
    n = a.shape[0]
    low = np.zeros((n, n))
    for j in range(n):
        d = a[j, j]
        for m in range(j):
            d -= low[j, m] * low[j, m]
        d = np.sqrt(max(d, 1e-300))
        low[j, j] = d
        for r in range(j + 1, n):
            t = a[j, r]
            for m in range(j):
                t -= low[r, m] * low[j, m]
            low[r, j] = t / d
    y = np.empty(n)
    for r in range(n):
        t = b[r]
        for m in range(r):
            t -= low[r, m] * y[m]
        y[r] = t / low[r, r]
    x = np.empty(n)
    for r in range(n - 1, -1, -1):
        t = y[r]
        for m in range(r + 1, n):
            t -= low[m, r] * x[m]
        x[r] = t / low[r, r]
    return x[0]
