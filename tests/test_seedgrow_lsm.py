"""The seed-and-grow least-squares fit (kernels.lsm) against a textbook Gauss-Newton: a per-sample
Jacobian added into the normal equations, a moments-only pass for the starting gain and offset, and
one for the final residual. The kernel sums by patch row and gains its sums afterwards (fewer
operations); both must give the same fit, and that fit must find the true warp of a synthetic pair."""
from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from colmap_bridge.mvs.seedgrow.kernels import _centre_b, _lerp_col, _sample_ok, _support, lsm


@njit
def _solve5_ref(M, r):
    """Gaussian elimination with partial pivoting for the 5x5 normal equations."""
    a = M.copy()
    b = r.copy()
    for c in range(5):
        p = c
        for i in range(c + 1, 5):
            if abs(a[i, c]) > abs(a[p, c]):
                p = i
        if abs(a[p, c]) < 1e-12:
            return False
        if p != c:
            for j in range(5):
                a[c, j], a[p, j] = a[p, j], a[c, j]
            b[c], b[p] = b[p], b[c]
        for i in range(c + 1, 5):
            f = a[i, c] / a[c, c]
            for j in range(c, 5):
                a[i, j] -= f * a[c, j]
            b[i] -= f * b[c]
    for c in range(4, -1, -1):
        acc = b[c]
        for j in range(c + 1, 5):
            acc -= a[c, j] * b[j]
        b[c] = acc / a[c, c]
    r[:] = b
    return True


@njit
def lsm_reference(A, B, Bgy, vA, vB, x, y, s0, sx0, sy0, n, step, iterations, bg, out, wk=0.0):
    """Gauss-Newton fit of the target patch to the reference one.

    Unknowns: disparity s, its gradients (sx, sy) across the patch, gain and offset. ``out``
    receives (s, sx, sy, gain, chi2_raw, ncc) with chi2_raw = sum r^2 / (1 + gain^2), the
    residual in units of one image's noise variance, scaled to the full patch when backdrop
    samples (<= bg) were left out. Returns False when the fit leaves the image or diverges.
    With ``wk`` > 0 the fit is weighted by the samples' support (_support, the target's centre
    taken at the current disparity) and chi2_raw is the weighted mean square times the patch size.
    """
    h, w = B.shape
    if not _sample_ok(vA, x, y):
        return False
    full = (2 * n + 1) ** 2
    r2 = float(n * step) ** 2 + 1.0
    ca = A[y, x]
    s, sx, sy = s0, sx0, sy0
    M = np.zeros((5, 5))
    g = np.zeros(5)
    # gain and offset start from the patches' moments at the starting warp
    gain = 1.0
    off = 0.0
    for it in range(iterations + 2):
        last = it == iterations + 1  # residual and correlation at the final warp
        cb = _centre_b(B, vB, x, y - s) if wk > 0.0 else 0.0
        if cb != cb:
            cb = 0.0
            kb = 0.0
        else:
            kb = 1.0
        sw = 0.0
        sa = 0.0
        saa = 0.0
        sb = 0.0
        sbb = 0.0
        sab = 0.0
        rr = 0.0
        m = 0
        M[:, :] = 0.0
        g[:] = 0.0
        for j in range(-n, n + 1):
            v = j * step
            ya = y + v
            for i in range(-n, n + 1):
                u = i * step
                xa = x + u
                if not _sample_ok(vA, xa, ya):
                    continue
                yb = ya - (s + sx * u + sy * v)
                if yb < 0.0 or yb >= h - 1 or not vB[int(yb), xa]:
                    continue
                a = A[ya, xa]
                b = _lerp_col(B, xa, yb)
                if a <= bg or b <= bg:
                    continue
                m += 1
                wt = _support(u, v, r2, a - ca, kb * (b - cb), wk)
                sw += wt
                sa += wt * a
                saa += wt * a * a
                sb += wt * b
                sbb += wt * b * b
                sab += wt * a * b
                if it == 0:
                    continue
                r = a - gain * b - off
                if last:
                    rr += wt * r * r
                    continue
                gy = _lerp_col(Bgy, xa, yb)
                # d(gain*b + off)/d(s, sx, sy, gain, off); b moves against the disparity
                j0 = -gain * gy
                jac = (j0, j0 * u, j0 * v, b, 1.0)
                for p in range(5):
                    g[p] += wt * jac[p] * r
                    for q in range(p, 5):
                        M[p, q] += wt * jac[p] * jac[q]
        if 2 * m < full:
            return False
        va = saa - sa * sa / sw
        vb = sbb - sb * sb / sw
        if va <= 0.0 or vb <= 0.0:
            return False
        if it == 0:
            gain = np.sqrt(va / vb)
            off = (sa - gain * sb) / sw
            continue
        if last:
            break
        for p in range(5):
            for q in range(p):
                M[p, q] = M[q, p]
        if not _solve5_ref(M, g):
            return False
        s += g[0]
        sx += g[1]
        sy += g[2]
        gain += g[3]
        off += g[4]
        if abs(s - s0) > 2.0 or abs(sx) > 2.0 or abs(sy) > 2.0 or gain <= 0.0:
            return False
    out[0] = s
    out[1] = sx
    out[2] = sy
    out[3] = gain
    out[4] = rr / (1.0 + gain * gain) * full / sw
    out[5] = (sab - sa * sb / sw) / np.sqrt(va * vb)
    return True




def _pair(seed: int, s0: float, sx: float, sy: float, gain: float, offset: float, noise: float):
    """Reference image A (a texture of random sinusoids, a dark backdrop corner) and the target B with
    B(x, y - s(x, y)) = (A(x, y) - offset) / gain, s = s0 + sx x + sy y: the affine warp lsm fits,
    both sampled from the continuous texture (no interpolation in the truth), an invalid strip in B."""
    rng = np.random.default_rng(seed)
    h, w = 120, 100
    freq = rng.uniform(-0.6, 0.6, (12, 2))  # rad / px: wavelengths of 10 px and more
    phase = rng.uniform(0, 2 * np.pi, 12)

    def texture(x, y):
        return 128 + 9 * np.sin(freq[:, 0] * x[..., None] + freq[:, 1] * y[..., None] + phase).sum(-1)

    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    A = texture(xx, yy)
    # target row r sees reference row y with r = y - s0 - sx x - sy y
    B = (texture(xx, (yy + s0 + sx * xx) / (1 - sy)) - offset) / gain + rng.normal(0, noise, (h, w))
    A[:12, :12] = 3.0  # backdrop
    vA = np.ones((h, w), bool)
    vB = np.ones((h, w), bool)
    vB[:, 90:] = False
    gy = np.zeros_like(B)
    gy[1:-1] = 0.5 * (B[2:] - B[:-2])
    return A, B, gy, vA, vB


@pytest.mark.parametrize("wk", [0.0, 1.0 / (2 * 24.0 ** 2)])
@pytest.mark.parametrize("n, step, iterations", [(4, 2, 2), (5, 1, 2), (3, 1, 3), (4, 3, 1)])
def test_lsm_matches_the_textbook_fit_and_finds_the_true_warp(wk, n, step, iterations):
    s0, sx, sy = 3.2, 0.02, -0.03
    A, B, gy, vA, vB = _pair(7, s0, sx, sy, gain=1.15, offset=-6.0, noise=0.5)
    fast, ref = np.empty(6), np.empty(6)
    errors = []
    for y in range(8, 112, 7):
        for x in range(6, 96, 9):  # patches over the backdrop corner and the invalid strip too
            start = s0 + sx * x + sy * y + 0.4  # off by 0.4 px, no slope: the fit must find both
            ok_fast = lsm(A, B, gy, vA, vB, x, y, start, 0.0, 0.0, n, step, iterations, 8.0, fast, wk)
            ok_ref = lsm_reference(A, B, gy, vA, vB, x, y, start, 0.0, 0.0, n, step, iterations, 8.0, ref, wk)
            assert ok_fast == ok_ref, (x, y)
            if not ok_ref:
                continue
            # same fit to rounding (the sums are taken in another order)
            np.testing.assert_allclose(fast, ref, rtol=1e-7, atol=1e-7 * max(1.0, abs(ref[4])))
            errors.append(abs(fast[0] - (s0 + sx * x + sy * y)))
    # the true disparity at the patch centre (the warp is affine: exact but for the noise and the
    # linear interpolation of the target); measured: median 0.009-0.015 px, largest 0.04-0.075 px
    assert len(errors) > 120
    assert np.median(errors) < 0.025 and max(errors) < 0.1
