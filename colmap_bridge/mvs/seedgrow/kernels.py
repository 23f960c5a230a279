"""Compiled kernels of the seed-and-grow matcher, all in rectified coordinates.

A reference pixel (x, y) matches the target pixel (x, y - s): s is the disparity along the
column. Patches are sampled on a (2n+1)^2 grid with a step, so an enlarged patch costs the same
as the fixed one. Sub-pixel matching is a least-squares fit of an affine disparity
s + sx*u + sy*v and a gain/offset (Gauss-Newton), the patch warp the slanted surface causes.
"""
from __future__ import annotations

import heapq

import numpy as np
from numba import njit, prange

from ..kernel import FAST, spread_step

NOT_SEEN = 1  # cross-pair status: the other pair cannot see the point (outside, occluded, no match)
CONSISTENT = 2
INCONSISTENT = 0  # the pairs disagree and the other pair's fit is the better one: the point goes
DISPUTED = 3  # the pairs disagree but this pair's fit is the better one: the point stays


@njit(cache=True, inline="always")
def _inside(valid, x, y):
    h, w = valid.shape
    if x < 0 or y < 0 or x >= w or y >= h:
        return False
    return valid[y, x]


@njit(cache=True, inline="always")
def _sample_ok(valid, x, y):
    """A patch sample is used when it lies on a valid pixel; patches that overhang the image (or
    the rectified image's frame) use the samples that remain, so matching reaches the border."""
    h, w = valid.shape
    return 0 <= x < w and 0 <= y < h and valid[y, x]


@njit(cache=True, inline="always")
def _support(u, v, r2, da, db, wk):
    """Support weight of a patch sample (adaptive support weights): a sample whose grey level
    differs from its patch centre's (da in the reference, db in the target) by several contrast
    scales counts little, so a patch straddling a depth edge is dominated by the side its centre
    lies on; the rim counts half as much as the middle (r2: the patch radius squared, plus one).
    The fall-off is a squared Cauchy, 1 / (1 + d^2 / (2 scale^2))^2, not a Gaussian: no exp per
    sample, and its tails keep enough of a textured patch for a stable correlation (measured on
    the cones pair: more density at the same bad-2 than a Gaussian). ``wk`` = 1 / (2 scale^2);
    0 = off (every sample counts 1, the plain patch)."""
    if wk <= 0.0:
        return 1.0
    q = 1.0 + wk * (da * da + db * db)
    return 1.0 / (q * q * (1.0 + (u * u + v * v) / r2))


@njit(cache=True, fastmath=FAST)
def ncc_at(A, B, vA, vB, x, y, s, sx, sy, n, step, min_std, bg, wk=0.0):
    """NCC of the reference patch at (x, y) with the target patch at (x, y - s), warped by the
    disparity gradient (sx, sy) across the patch (linear interpolation along the column).
    Samples at or below the backdrop level ``bg`` in either image are left out, so patches on
    the silhouette correlate the subject only; at least half the samples must remain. With
    ``wk`` > 0 the samples are weighted by their support (_support): a weighted NCC."""
    h = B.shape[0]
    if not _inside(vA, x, y) or A[y, x] <= bg:
        return -2.0
    ca = A[y, x]
    cb = _centre_b(B, vB, x, y - s)
    r2 = float(n * step) ** 2 + 1.0
    sw = 0.0
    sa = 0.0
    saa = 0.0
    sb = 0.0
    sbb = 0.0
    sab = 0.0
    m = 0
    # the unweighted moments, for the texture floor: the weights favour samples like the centre,
    # whose spread is smaller than the patch's texture; flat patches are told by the whole patch
    ta = 0.0
    taa = 0.0
    tb = 0.0
    tbb = 0.0
    for j in range(-n, n + 1):
        v = j * step
        ya = y + v
        for i in range(-n, n + 1):
            u = i * step
            xa = x + u
            if not _sample_ok(vA, xa, ya):
                continue
            yb = ya - (s + sx * u + sy * v)
            if yb < 0.0 or yb >= h - 1:
                continue
            y0 = int(yb)
            if not vB[y0, xa]:
                continue
            t = yb - y0
            a = A[ya, xa]
            b = B[y0, xa] * (1.0 - t) + B[y0 + 1, xa] * t
            if a <= bg or b <= bg:
                continue
            m += 1
            ta += a
            taa += a * a
            tb += b
            tbb += b * b
            wt = _support(u, v, r2, a - ca, (b - cb) if cb == cb else 0.0, wk)
            sw += wt
            sa += wt * a
            saa += wt * a * a
            sb += wt * b
            sbb += wt * b * b
            sab += wt * a * b
    if 2 * m < (2 * n + 1) ** 2:
        return -2.0
    if taa - ta * ta / m < min_std * min_std * m or tbb - tb * tb / m < min_std * min_std * m:
        return -2.0
    va = saa - sa * sa / sw
    vb = sbb - sb * sb / sw
    if va <= 0.0 or vb <= 0.0:
        return -2.0
    return (sab - sa * sb / sw) / np.sqrt(va * vb)


@njit(cache=True, inline="always")
def _centre_b(B, vB, x, yb):
    """The target's grey level where the reference centre matches (nan outside)."""
    h = B.shape[0]
    if yb < 0.0 or yb >= h - 1:
        return np.nan
    y0 = int(yb)
    if not vB[y0, x]:
        return np.nan
    t = yb - y0
    return B[y0, x] * (1.0 - t) + B[y0 + 1, x] * t


@njit(cache=True, inline="always")
def _parabola(cm, c0, cp):
    den = cm - 2.0 * c0 + cp
    if den >= 0.0:
        return 0.0
    off = 0.5 * (cm - cp) / den
    return min(0.5, max(-0.5, off))


@njit(cache=True)
def match_near(A, B, vA, vB, x, y, guess, sx, sy, search, n, step, min_std, bg, wk=0.0):
    """Best of the disparities guess + k (|k| <= search, following the slope two more steps if
    the best is at the end), refined by a parabola; patches warped by (sx, sy).
    Returns (disparity, ncc)."""
    # every correlation is taken once: the parabola's neighbours are usually among those searched
    pad = search + 3
    scores = np.full(2 * pad + 1, np.nan)
    lo = -search
    hi = search
    best = -3.0
    kb = lo
    for k in range(lo, hi + 1):
        v = ncc_at(A, B, vA, vB, x, y, guess + k, sx, sy, n, step, min_std, bg, wk)
        scores[k + pad] = v
        if v > best:
            best = v
            kb = k
    for _ in range(2):
        if kb == lo:
            lo -= 1
            v = ncc_at(A, B, vA, vB, x, y, guess + lo, sx, sy, n, step, min_std, bg, wk)
            scores[lo + pad] = v
            if v > best:
                best = v
                kb = lo
            else:
                break
        elif kb == hi:
            hi += 1
            v = ncc_at(A, B, vA, vB, x, y, guess + hi, sx, sy, n, step, min_std, bg, wk)
            scores[hi + pad] = v
            if v > best:
                best = v
                kb = hi
            else:
                break
        else:
            break
    if best < -1.0:
        return np.nan, -2.0
    cm = scores[kb - 1 + pad]
    if cm != cm:
        cm = ncc_at(A, B, vA, vB, x, y, guess + kb - 1, sx, sy, n, step, min_std, bg, wk)
    cp = scores[kb + 1 + pad]
    if cp != cp:
        cp = ncc_at(A, B, vA, vB, x, y, guess + kb + 1, sx, sy, n, step, min_std, bg, wk)
    if cm < -1.0 or cp < -1.0:
        return guess + kb, best
    return guess + kb + _parabola(cm, best, cp), best


@njit(cache=True)
def match_adaptive(A, B, vA, vB, x, y, guess, sx, sy, search, levels, adaptive, min_std, bg, wk=0.0):
    """match_near with the fixed patch, then larger patches while the correlation stays below
    ``adaptive``. ``levels`` rows are (n, step). Returns (disparity, ncc, level)."""
    s, c = match_near(A, B, vA, vB, x, y, guess, sx, sy, search, levels[0, 0], levels[0, 1], min_std, bg, wk)
    lvl = 0
    for k in range(1, levels.shape[0]):
        if c >= adaptive:
            break
        s2, c2 = match_near(A, B, vA, vB, x, y, guess, sx, sy, search, levels[k, 0], levels[k, 1], min_std, bg, wk)
        if c2 > c:
            s, c, lvl = s2, c2, k
    return s, c, lvl


@njit(cache=True, inline="always")
def _lerp_col(img, x, yf):
    y0 = int(np.floor(yf))
    t = yf - y0
    return img[y0, x] * (1.0 - t) + img[y0 + 1, x] * t


@njit(cache=True, fastmath=FAST)
def _solve5(M):
    """Gaussian elimination with partial pivoting of the 5x5 normal equations augmented by their
    right-hand side (M[:, 5]), in place; the solution goes to M[:, 5]."""
    for c in range(5):
        p = c
        for i in range(c + 1, 5):
            if abs(M[i, c]) > abs(M[p, c]):
                p = i
        if abs(M[p, c]) < 1e-12:
            return False
        if p != c:
            for j in range(c, 6):
                M[c, j], M[p, j] = M[p, j], M[c, j]
        for i in range(c + 1, 5):
            f = M[i, c] / M[c, c]
            for j in range(c, 6):
                M[i, j] -= f * M[c, j]
    for c in range(4, -1, -1):
        acc = M[c, 5]
        for j in range(c + 1, 5):
            acc -= M[c, j] * M[j, 5]
        M[c, 5] = acc / M[c, c]
    return True


@njit(cache=True, fastmath=FAST)
def lsm(A, B, Bgy, vA, vB, x, y, s0, sx0, sy0, n, step, iterations, bg, out, wk=0.0, final=True):
    """Gauss-Newton fit of the target patch to the reference one.

    Unknowns: disparity s, its gradients (sx, sy) across the patch, gain and offset. ``out``
    receives (s, sx, sy, gain, chi2_raw, ncc) with chi2_raw = sum r^2 / (1 + gain^2), the
    residual in units of one image's noise variance, scaled to the full patch when backdrop
    samples (<= bg) were left out. Returns False when the fit leaves the image or diverges.
    With ``wk`` > 0 the fit is weighted by the samples' support (_support, the target's centre
    taken at the current disparity) and chi2_raw is the weighted mean square times the patch size.
    ``final`` False: only the warp is wanted (out[4], out[5] are nan), and the pass at the final
    warp that measures the residual and the correlation is left out.

    One pass over the patch per iteration, plus one at the final warp: the Jacobian of a sample is
    (-gain gy, -gain gy u, -gain gy v, b, 1), so the normal equations and the gradient are sums of
    gy^2, gy b, gy, gy a against 1, u, v (and their products), gained afterwards, and the patch
    moments. Those sums do not need the gain or offset, so the first pass also gives the starting
    gain and offset (from its moments), and the sums over u are taken per patch row, whose v is
    one number.
    """
    h, w = B.shape
    if not _inside(vA, x, y):
        return False
    full = (2 * n + 1) ** 2
    r2 = float(n * step) ** 2 + 1.0
    ca = A[y, x]
    s, sx, sy = s0, sx0, sy0
    M = np.empty((5, 6))  # normal equations | gradient
    gain = 1.0
    off = 0.0
    sw = sa = saa = sb = sbb = sab = 0.0
    for it in range(iterations + (1 if final else 0)):
        last = it == iterations  # moments (residual, correlation) at the final warp only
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
        m = 0
        # sums of w gy^2 (k: 1, u, v, uu, uv, vv), w gy b (e), w gy (t), w gy a (d) (1, u, v)
        k0 = k1 = k2 = k11 = k12 = k22 = 0.0
        e0 = e1 = e2 = 0.0
        t0 = t1 = t2 = 0.0
        d0 = d1 = d2 = 0.0
        for j in range(-n, n + 1):
            v = float(j * step)
            ya = y + j * step
            if ya < 0 or ya >= h:
                continue
            base = ya - s - sy * v
            # unsigned indices (all checked >= 0): numba then leaves out the negative-index wrap
            yu = np.uint64(ya)
            rk = rku = rkuu = 0.0
            re = reu = 0.0
            rt = rtu = 0.0
            rd = rdu = 0.0
            for i in range(-n, n + 1):
                xa = x + i * step
                if xa < 0 or xa >= w:
                    continue
                xu = np.uint64(xa)
                if not vA[yu, xu]:
                    continue
                u = float(i * step)
                yb = base - sx * u
                if yb < 0.0 or yb >= h - 1:
                    continue
                y0 = int(yb)
                y0u = np.uint64(y0)
                if not vB[y0u, xu]:
                    continue
                t = yb - y0
                a = A[yu, xu]
                b = B[y0u, xu] * (1.0 - t) + B[y0u + np.uint64(1), xu] * t
                if a <= bg or b <= bg:
                    continue
                m += 1
                wt = _support(u, v, r2, a - ca, kb * (b - cb), wk)
                wa = wt * a
                wb = wt * b
                sw += wt
                sa += wa
                saa += wa * a
                sb += wb
                sbb += wb * b
                sab += wa * b
                if last:
                    continue
                gy = Bgy[y0u, xu] * (1.0 - t) + Bgy[y0u + np.uint64(1), xu] * t
                wg = wt * gy
                wgg = wg * gy
                wggu = wgg * u
                rk += wgg
                rku += wggu
                rkuu += wggu * u
                wgb = wg * b
                re += wgb
                reu += wgb * u
                rt += wg
                rtu += wg * u
                wga = wg * a
                rd += wga
                rdu += wga * u
            if last:
                continue
            k0 += rk
            k1 += rku
            k2 += v * rk
            k11 += rkuu
            k12 += v * rku
            k22 += v * v * rk
            e0 += re
            e1 += reu
            e2 += v * re
            t0 += rt
            t1 += rtu
            t2 += v * rt
            d0 += rd
            d1 += rdu
            d2 += v * rd
        if 2 * m < full:
            return False
        va = saa - sa * sa / sw
        vb = sbb - sb * sb / sw
        if va <= 0.0 or vb <= 0.0:
            return False
        if it == 0:
            # gain and offset start from the patches' moments at the starting warp
            gain = np.sqrt(va / vb)
            off = (sa - gain * sb) / sw
        if last:
            break
        gg = gain * gain
        M[0, 0] = gg * k0
        M[0, 1] = gg * k1
        M[0, 2] = gg * k2
        M[1, 1] = gg * k11
        M[1, 2] = gg * k12
        M[2, 2] = gg * k22
        M[0, 3] = -gain * e0
        M[1, 3] = -gain * e1
        M[2, 3] = -gain * e2
        M[0, 4] = -gain * t0
        M[1, 4] = -gain * t1
        M[2, 4] = -gain * t2
        M[3, 3] = sbb
        M[3, 4] = sb
        M[4, 4] = sw
        for p in range(5):
            for q in range(p):
                M[p, q] = M[q, p]
        # the gradient sum w jac r, r = a - gain b - off
        M[0, 5] = -gain * (d0 - gain * e0 - off * t0)
        M[1, 5] = -gain * (d1 - gain * e1 - off * t1)
        M[2, 5] = -gain * (d2 - gain * e2 - off * t2)
        M[3, 5] = sab - gain * sbb - off * sb
        M[4, 5] = sa - gain * sb - off * sw
        if not _solve5(M):
            return False
        s += M[0, 5]
        sx += M[1, 5]
        sy += M[2, 5]
        gain += M[3, 5]
        off += M[4, 5]
        if abs(s - s0) > 2.0 or abs(sx) > 2.0 or abs(sy) > 2.0 or gain <= 0.0:
            return False
    if not final:
        out[0] = s
        out[1] = sx
        out[2] = sy
        out[3] = gain
        out[4] = np.nan
        out[5] = np.nan
        return True
    # sum w r^2 at the final warp, from its moments
    rr = saa - 2.0 * gain * sab - 2.0 * off * sa + gain * gain * sbb + 2.0 * gain * off * sb + off * off * sw
    out[0] = s
    out[1] = sx
    out[2] = sy
    out[3] = gain
    out[4] = max(rr, 0.0) / (1.0 + gain * gain) * full / sw
    out[5] = (sab - sa * sb / sw) / np.sqrt(va * vb)
    return True


@njit(cache=True, parallel=True)
def search_seeds(A, B, vA, vB, xs, ys, dmin, dmax, n, step, min_std, bg, out, wk=0.0):
    """Full search along each seed's column between disparities dmin..dmax (per seed).
    ``out`` rows: (disparity, ncc, second-best ncc away from the peak)."""
    for k in prange(xs.shape[0]):
        best = -3.0
        kb = -1
        lo = int(np.floor(dmin[k]))
        hi = int(np.ceil(dmax[k]))
        scores = np.full(hi - lo + 1, -3.0)
        for d in range(lo, hi + 1):
            v = ncc_at(A, B, vA, vB, xs[k], ys[k], float(d), 0.0, 0.0, n, step, min_std, bg, wk)
            scores[d - lo] = v
            if v > best:
                best = v
                kb = d
        second = -3.0
        for d in range(lo, hi + 1):
            if abs(d - kb) > 2 and scores[d - lo] > second:
                second = scores[d - lo]
        s = float(kb)
        if lo < kb < hi:
            s += _parabola(scores[kb - 1 - lo], best, scores[kb + 1 - lo])
        out[k, 0] = s
        out[k, 1] = best
        out[k, 2] = second


@njit(cache=True, nogil=True)
def grow(A, B, Bgy, vA, vB, seed_x, seed_y, seed_fit, seed_level, levels, adaptive, min_ncc, search, max_step, min_std,
         bg, iterations, max_chi2_raw, allowed, x0, y0, x1, y1, fit, level, cancel_flag, wk=0.0):
    """Best-first growth inside the window [y0, y1) x [x0, x1): the best match in the queue is
    accepted; each unmatched 8-neighbour is predicted from its disparity and fitted warp, matched
    there with the warped patch, refined by least squares and queued by its correlation. Each
    pixel is matched once, by the best neighbour that reaches it first (a failed pixel is retried
    from up to three neighbours). Growth enters only window pixels where ``allowed`` that ``fit``
    does not hold already. Seeds in the window's one-pixel ring (accepted pixels of the next
    window) only pass their prediction in. ``fit[y, x]`` receives (s, sx, sy, gain, chi2_raw, ncc)
    and ``level`` the patch size of accepted pixels; nothing outside the window is written, so
    windows that do not overlap grow in parallel. ``wk``: the patches' support weights (_support).
    Returns the number of pixels accepted."""
    h, w = level.shape
    lh = y1 - y0 + 2  # the window and its ring, in local coordinates (ly = y - y0 + 1)
    lw = x1 - x0 + 2
    cand = np.full((lh, lw, 6), np.nan)
    cand_l = np.zeros((lh, lw), dtype=np.int8)
    state = np.zeros((lh, lw), dtype=np.uint8)  # 0 untouched, 1 queued, 2 accepted, 3 failed
    tries = np.zeros((lh, lw), dtype=np.uint8)
    for y in range(y0, y1):
        for x in range(x0, x1):
            if np.isfinite(fit[y, x, 0]):
                state[y - y0 + 1, x - x0 + 1] = 2
    max_tries = 3
    heap = [(0.0, 0)]
    heap.pop()
    for k in range(seed_x.shape[0]):
        lx, ly = seed_x[k] - x0 + 1, seed_y[k] - y0 + 1
        if lx < 0 or ly < 0 or lx >= lw or ly >= lh:
            continue
        if state[ly, lx] == 0 or (state[ly, lx] == 1 and seed_fit[k, 5] > cand[ly, lx, 5]):
            state[ly, lx] = 1
            cand[ly, lx] = seed_fit[k]
            cand_l[ly, lx] = seed_level[k]
            heapq.heappush(heap, (-seed_fit[k, 5], ly * lw + lx))
    accepted = 0
    res = np.empty(6)
    tmp = np.empty(6)
    while len(heap) > 0:
        neg, idx = heapq.heappop(heap)
        ly = idx // lw
        lx = idx - ly * lw
        if state[ly, lx] != 1:
            continue
        state[ly, lx] = 2
        y = ly + y0 - 1
        x = lx + x0 - 1
        if y0 <= y < y1 and x0 <= x < x1:
            fit[y, x] = cand[ly, lx]
            level[y, x] = cand_l[ly, lx]
            accepted += 1
            if (accepted & 0xFFF) == 0 and cancel_flag[0]:
                break
        s, gx, gy = cand[ly, lx, 0], cand[ly, lx, 1], cand[ly, lx, 2]
        l_here = cand_l[ly, lx]
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                nx = x + dx
                ny = y + dy
                if (dx == 0 and dy == 0) or nx < x0 or ny < y0 or nx >= x1 or ny >= y1:
                    continue
                mx = nx - x0 + 1
                my = ny - y0 + 1
                # a pixel that failed may succeed from another neighbour's prediction, a few times
                if state[my, mx] == 1 or state[my, mx] == 2 or tries[my, mx] >= max_tries or not vA[ny, nx] \
                        or not allowed[ny, nx]:
                    continue
                state[my, mx] = 3
                tries[my, mx] += 1
                guess = s + gx * dx + gy * dy
                # the prediction is usually within a tenth of a pixel: fit there first, and search
                # only where that fit is poor
                l2 = l_here
                good = lsm(A, B, Bgy, vA, vB, nx, ny, guess, gx, gy, levels[l2, 0], levels[l2, 1], iterations, bg, res, wk)
                if not good or res[5] < adaptive or res[4] > max_chi2_raw:
                    # a poor fit: search near the prediction with every patch size (larger ones for
                    # weak texture, the smaller one for strongly warped, oblique surface) and keep
                    # the best fit that passes
                    best = -3.0
                    for lv in range(levels.shape[0]):
                        s2, c2 = match_near(A, B, vA, vB, nx, ny, guess, gx, gy, search, levels[lv, 0], levels[lv, 1],
                                            min_std, bg, wk)
                        if c2 < min_ncc or abs(s2 - guess) > max_step:
                            continue
                        if not lsm(A, B, Bgy, vA, vB, nx, ny, s2, gx, gy, levels[lv, 0], levels[lv, 1], iterations, bg, tmp, wk):
                            continue
                        if tmp[5] > best and tmp[4] <= max_chi2_raw and abs(tmp[0] - guess) <= max_step:
                            best = tmp[5]
                            l2 = lv
                            res[:] = tmp
                    if best < min_ncc:
                        continue
                elif abs(res[0] - guess) > max_step:
                    continue
                state[my, mx] = 1
                cand[my, mx] = res
                cand_l[my, mx] = l2
                heapq.heappush(heap, (-res[5], my * lw + mx))
    return accepted


@njit(cache=True, parallel=True)
def refine_all(A, B, Bgy, vA, vB, disparity, level, levels, iterations, bg, out, ok, wk=0.0):
    """Least-squares refinement of every grown pixel, started from the grown disparity and its
    local gradients. ``out[y, x]`` = (s, sx, sy, gain, chi2_raw, ncc)."""
    h, w = disparity.shape
    spread = spread_step(h)  # the subject's rows shared evenly by the threads
    for i_ in prange(h):
        y = (i_ * spread) % h
        res = np.empty(6)
        for x in range(w):
            s = disparity[y, x]
            if not np.isfinite(s):
                continue
            sx = 0.0
            sy = 0.0
            if 0 < x < w - 1 and np.isfinite(disparity[y, x - 1]) and np.isfinite(disparity[y, x + 1]):
                sx = 0.5 * (disparity[y, x + 1] - disparity[y, x - 1])
            if 0 < y < h - 1 and np.isfinite(disparity[y - 1, x]) and np.isfinite(disparity[y + 1, x]):
                sy = 0.5 * (disparity[y + 1, x] - disparity[y - 1, x])
            lv = level[y, x]
            if lsm(A, B, Bgy, vA, vB, x, y, s, sx, sy, levels[lv, 0], levels[lv, 1], iterations, bg, res, wk):
                for k in range(6):
                    out[y, x, k] = res[k]
                ok[y, x] = True


@njit(cache=True, parallel=True)
def polish_all(A, B, Bgy, vA, vB, fit, n, step, iterations, bg, max_change, wk=0.0):
    """Final least-squares fit of every accepted pixel with a small dense patch, started from its
    growth fit: the wide matching patch is robust, but over its span the surface bends beyond an
    affine warp, which a small patch does not see. Only the disparity and its gradients change."""
    h, w = fit.shape[:2]
    spread = spread_step(h)  # the subject's rows shared evenly by the threads
    for i_ in prange(h):
        y = (i_ * spread) % h
        res = np.empty(6)
        for x in range(w):
            s = fit[y, x, 0]
            if not np.isfinite(s):
                continue
            # only the warp changes: the residual and correlation at the final warp are not needed
            if lsm(A, B, Bgy, vA, vB, x, y, s, fit[y, x, 1], fit[y, x, 2], n, step, iterations, bg, res, wk, False) \
                    and abs(res[0] - s) <= max_change:
                fit[y, x, 0] = res[0]
                fit[y, x, 1] = res[1]
                fit[y, x, 2] = res[2]


@njit(cache=True, inline="always")
def _bilinear_valid(img, u, v):
    """Bilinear sample where all four neighbours are finite, else nan."""
    h, w = img.shape
    x0 = int(np.floor(u))
    y0 = int(np.floor(v))
    if x0 < 0 or y0 < 0 or x0 + 1 >= w or y0 + 1 >= h:
        return np.nan
    a = img[y0, x0]
    b = img[y0, x0 + 1]
    c = img[y0 + 1, x0]
    d = img[y0 + 1, x0 + 1]
    if not (np.isfinite(a) and np.isfinite(b) and np.isfinite(c) and np.isfinite(d)):
        return np.nan
    tx = u - x0
    ty = v - y0
    return (a * (1 - tx) + b * tx) * (1 - ty) + (c * (1 - tx) + d * tx) * ty


@njit(cache=True, inline="always")
def _project(Rm, c, K, X0, X1, X2):
    p0 = Rm[0, 0] * (X0 - c[0]) + Rm[0, 1] * (X1 - c[1]) + Rm[0, 2] * (X2 - c[2])
    p1 = Rm[1, 0] * (X0 - c[0]) + Rm[1, 1] * (X1 - c[1]) + Rm[1, 2] * (X2 - c[2])
    p2 = Rm[2, 0] * (X0 - c[0]) + Rm[2, 1] * (X1 - c[1]) + Rm[2, 2] * (X2 - c[2])
    return p0, p1, p2, K[0, 0] * p0 / p2 + K[0, 2], K[1, 1] * p1 / p2 + K[1, 2]


@njit(cache=True)
def _triangulate_gn(obs, Rs, cs, Ks, nobs, X, sigma, iterations):
    """Gauss-Newton on a world point from pixel observations in several pinhole views; returns
    the chi-squared of the reprojection residuals (in units of sigma^2)."""
    for it in range(iterations + 1):
        H = np.zeros((3, 3))
        g = np.zeros(3)
        chi2 = 0.0
        for k in range(nobs):
            Rm = Rs[k]
            p0, p1, p2, u, v = _project(Rm, cs[k], Ks[k], X[0], X[1], X[2])
            ru = obs[k, 0] - u
            rv = obs[k, 1] - v
            chi2 += (ru * ru + rv * rv) / (sigma * sigma)
            if it == iterations:
                continue
            fx = Ks[k][0, 0]
            fy = Ks[k][1, 1]
            iz = 1.0 / p2
            for q in range(3):
                ju = fx * (Rm[0, q] - p0 * iz * Rm[2, q]) * iz
                jv = fy * (Rm[1, q] - p1 * iz * Rm[2, q]) * iz
                g[q] += ju * ru + jv * rv
                for r in range(3):
                    jur = fx * (Rm[0, r] - p0 * iz * Rm[2, r]) * iz
                    jvr = fy * (Rm[1, r] - p1 * iz * Rm[2, r]) * iz
                    H[q, r] += ju * jur + jv * jvr
        if it == iterations:
            return chi2
        dx = np.linalg.solve(H, g)
        X += dx
    return 0.0


@njit(cache=True, inline="always")
def _baseline_of(rect_R, c_ref, c_tgt):
    return (rect_R[1, 0] * (c_tgt[0] - c_ref[0]) + rect_R[1, 1] * (c_tgt[1] - c_ref[1])
            + rect_R[1, 2] * (c_tgt[2] - c_ref[2]))


@njit(cache=True, parallel=True)
def cross_check(depth, chi2, rect_R, c_ref, c_tgt, K, o_depth, o_chi2, o_R, o_cref, o_ctgt, o_K, o_baseline,
                oA, oB, oBgy, ovA, ovB, levels, min_ncc, max_chi2_raw, noise_scale, iterations, bg,
                precision, occlusion, sigma, status, refined, chi2_geo, wk=0.0):
    """Check every point of one pair against the other pair.

    The other pair's own depth map is used where it has a depth at the point's projection; where
    it has none, the point is matched in the other pair's images. Agreement within ``precision``
    mm makes the point CONSISTENT and re-triangulates it from all four views (Gauss-Newton).
    On disagreement (or the other pair seeing surface behind the point: free space) one of the
    two is wrong: the one with the larger photometric chi-squared (``chi2``, ``o_chi2``) is
    INCONSISTENT, the other DISPUTED. Anything the other pair cannot see is NOT_SEEN.
    """
    h, w = depth.shape
    oh, ow = o_depth.shape
    f = K[1, 1]
    Rs = np.empty((4, 3, 3))
    cs = np.empty((4, 3))
    Ks = np.empty((4, 3, 3))
    for k in range(2):
        Rs[k] = rect_R
        Rs[k + 2] = o_R
        Ks[k] = K
        Ks[k + 2] = o_K
    cs[0] = c_ref
    cs[1] = c_tgt
    cs[2] = o_cref
    cs[3] = o_ctgt
    spread = spread_step(h)  # the subject's rows shared evenly by the threads
    for i_ in prange(h):
        y = (i_ * spread) % h
        obs = np.empty((4, 2))
        X = np.empty(3)
        res = np.empty(6)
        for x in range(w):
            z = depth[y, x]
            if not np.isfinite(z):
                continue
            refined[y, x] = z
            status[y, x] = NOT_SEEN
            # world point of the reference pixel
            r0 = (x - K[0, 2]) / K[0, 0] * z
            r1 = (y - K[1, 2]) / K[1, 1] * z
            for q in range(3):
                X[q] = c_ref[q] + rect_R[0, q] * r0 + rect_R[1, q] * r1 + rect_R[2, q] * z
            p0, p1, p2, u, v = _project(o_R, o_cref, o_K, X[0], X[1], X[2])
            if p2 <= 0 or u < 0 or v < 0 or u > ow - 1 or v > oh - 1 or not ovA[int(v + 0.5), int(u + 0.5)]:
                continue
            ray = np.sqrt(p0 * p0 + p1 * p1 + p2 * p2) / p2
            zo = _bilinear_valid(o_depth, u, v)
            if np.isfinite(zo):
                sd = o_K[1, 1] * o_baseline / zo
                ou, ov = u, v
                o_fit = o_chi2[int(v + 0.5), int(u + 0.5)]
            else:
                # no depth of its own there: fit the other pair's patches at the predicted
                # disparity; only a good fit is a match, anything else cannot confirm or refute
                ui = int(u + 0.5)
                vi = int(v + 0.5)
                if not lsm(oA, oB, oBgy, ovA, ovB, ui, vi, o_K[1, 1] * o_baseline / p2, 0.0, 0.0, levels[0, 0],
                           levels[0, 1], iterations, bg, res, wk) or res[5] < min_ncc or res[4] > max_chi2_raw:
                    continue
                # the fitted disparity plane, read at the exact projection
                sd = res[0] + res[1] * (u - ui) + res[2] * (v - vi)
                zo = o_K[1, 1] * o_baseline / sd
                ou, ov = u, v
                o_fit = res[4] * noise_scale
            if zo < p2 - occlusion:
                continue  # the other pair sees nearer surface there: the point is hidden from it
            if abs(zo - p2) * ray > precision:
                # nan (no fit known there) never wins against a known fit
                status[y, x] = DISPUTED if chi2[y, x] <= o_fit or not np.isfinite(o_fit) else INCONSISTENT
                continue
            status[y, x] = CONSISTENT
            obs[0, 0] = x
            obs[0, 1] = y
            obs[1, 0] = x  # rectified: the target sees the point in the same column
            obs[1, 1] = y - f * _baseline_of(rect_R, c_ref, c_tgt) / z
            obs[2, 0] = ou
            obs[2, 1] = ov
            obs[3, 0] = ou
            obs[3, 1] = ov - sd
            chi2_geo[y, x] = _triangulate_gn(obs, Rs, cs, Ks, 4, X, sigma, 2)
            refined[y, x] = (rect_R[2, 0] * (X[0] - c_ref[0]) + rect_R[2, 1] * (X[1] - c_ref[1])
                             + rect_R[2, 2] * (X[2] - c_ref[2]))


@njit(cache=True, inline="always")
def _point(K, z, x, y):
    d = z[y, x]
    return (x - K[0, 2]) / K[0, 0] * d, (y - K[1, 2]) / K[1, 1] * d, d


@njit(cache=True, inline="always")
def _derivative(K, z, x, y, ax, ay):
    """Change of the rectified point per pixel along (ax, ay): central, else one-sided."""
    h, w = z.shape
    xp, yp, xm, ym = x + ax, y + ay, x - ax, y - ay
    plus = xp < w and yp < h and np.isfinite(z[yp, xp])
    minus = xm >= 0 and ym >= 0 and np.isfinite(z[ym, xm])
    if not (plus or minus):
        return False, 0.0, 0.0, 0.0
    a0, a1, a2 = _point(K, z, xp, yp) if plus else _point(K, z, x, y)
    b0, b1, b2 = _point(K, z, xm, ym) if minus else _point(K, z, x, y)
    k = 0.5 if plus and minus else 1.0
    return True, (a0 - b0) * k, (a1 - b1) * k, (a2 - b2) * k


@njit(cache=True, parallel=True)
def rect_normals(K, z, out):
    """Unit normals (rectified frame, facing the camera) of a rectified depth map; nan where no
    neighbour gives a derivative along one of the axes."""
    h, w = z.shape
    spread = spread_step(h)  # the subject's rows shared evenly by the threads
    for i_ in prange(h):
        y = (i_ * spread) % h
        for x in range(w):
            out[y, x, 0] = np.nan
            out[y, x, 1] = np.nan
            out[y, x, 2] = np.nan
            if not np.isfinite(z[y, x]):
                continue
            okx, ux, uy, uz = _derivative(K, z, x, y, 1, 0)
            oky, vx, vy, vz = _derivative(K, z, x, y, 0, 1)
            if not (okx and oky):
                continue
            nx = uy * vz - uz * vy
            ny = uz * vx - ux * vz
            nz = ux * vy - uy * vx
            length = np.sqrt(nx * nx + ny * ny + nz * nz)
            if length == 0.0:
                continue
            px, py, pz = _point(K, z, x, y)
            if nx * px + ny * py + nz * pz > 0:
                length = -length
            out[y, x, 0] = nx / length
            out[y, x, 1] = ny / length
            out[y, x, 2] = nz / length


@njit(cache=True, inline="always")
def _cover(out, out_ncc, with_ncc, x, t0, t1, s0, s1, c):
    """Column x of the target rows between t0 and t1 (the forward-mapped rows of two neighbouring
    reference pixels with disparities s0, s1) gets the linearly interpolated disparity where it
    holds nothing yet or a farther surface (the nearest surface is the one the target sees); with
    ``with_ncc`` the covering match's correlation ``c`` goes to ``out_ncc`` too."""
    h = out.shape[0]
    lo = int(np.ceil(t0))
    hi = int(np.floor(t1))
    for r in range(max(lo, 0), min(hi, h - 1) + 1):
        a = (r - t0) / (t1 - t0)
        v = s0 + a * (s1 - s0)
        if not (out[r, x] >= v):  # nan (nothing yet) or a farther surface
            out[r, x] = v
            if with_ncc:
                out_ncc[r, x] = c


@njit(cache=True, parallel=True)
def invert_visible(disparity, ncc, out, out_ncc):
    """The disparity map the target view sees, from the reference one (the target pixel (x, r)
    matches reference row r + out[r, x]). Along each column the reference rows y, y + 1 of one
    continuous surface (no step over 1 px) cover the target rows between y - s(y) and
    y + 1 - s(y + 1); where several surfaces cover a target row the nearest (largest disparity)
    is the one the target sees. ``out_ncc`` carries the correlation of the covering match."""
    h, w = disparity.shape
    for x in prange(w):
        for y in range(h - 1):
            s0 = disparity[y, x]
            s1 = disparity[y + 1, x]
            if not (np.isfinite(s0) and np.isfinite(s1)):
                continue
            t0 = y - s0
            t1 = y + 1 - s1
            if t1 <= t0 or t1 - t0 > 2.0:
                continue
            _cover(out, out_ncc, True, x, t0, t1, s0, s1, min(ncc[y, x], ncc[y + 1, x]))


@njit(cache=True, inline="always")
def _continuous(disparity, x, y, max_step):
    """Whether reference rows y, y + 1 of column x hold one continuous surface: their disparity
    step is within the growth's step limit, or (a surface the reference sees at a grazing angle,
    stretched in the target) the step continues the slope y - 1 -> y and y + 1 -> y + 2 to within
    that limit on each side that has one (at least one): the surface bends by less than a step
    there, where a depth jump is a step neither neighbour shares."""
    h = disparity.shape[0]
    step = disparity[y + 1, x] - disparity[y, x]
    if abs(step) <= max_step:
        return True
    sides = 0
    if y >= 1 and np.isfinite(disparity[y - 1, x]):
        if not abs(step - (disparity[y, x] - disparity[y - 1, x])) <= max_step:
            return False
        sides += 1
    if y + 2 < h and np.isfinite(disparity[y + 2, x]):
        if not abs(step - (disparity[y + 2, x] - disparity[y + 1, x])) <= max_step:
            return False
        sides += 1
    return sides > 0


@njit(cache=True, parallel=True)
def invert_surface(disparity, max_step, out):
    """The disparity map the target view sees, from the reference one, rasterised: the rectified
    pair maps column x to column x, so the triangles of three neighbouring reference pixels cover,
    in each column, the target rows between the forward-mapped rows y - s(y) and y + 1 - s(y + 1)
    of two vertically neighbouring pixels; those rows get the linear interpolation where the two
    hold one continuous surface (``_continuous``), never across a hole, a jump or a fold; where
    several surfaces cover a target row the nearest (largest disparity) is the one it sees.
    Identical to invert_visible where the step is within ``max_step``."""
    h, w = disparity.shape
    for x in prange(w):
        for y in range(h - 1):
            s0 = disparity[y, x]
            s1 = disparity[y + 1, x]
            if not (np.isfinite(s0) and np.isfinite(s1)):
                continue
            t0 = y - s0
            t1 = y + 1 - s1
            if t1 <= t0 or not _continuous(disparity, x, y, max_step):
                continue
            _cover(out, out, False, x, t0, t1, s0, s1, 0.0)


@njit(cache=True, inline="always")
def _nearest_pixel(u, v, h, w):
    """The pixel cv2.remap's INTER_NEAREST reads for map point (u, v) (rounded half to even, as
    its float maps are), -1 outside (its BORDER_CONSTANT)."""
    xi = int(np.rint(u))
    yi = int(np.rint(v))
    if xi < 0 or yi < 0 or xi >= w or yi >= h:
        return -1, -1
    return xi, yi


@njit(cache=True, parallel=True)
def nearest(img, u, v, out):
    """out[r, c] = img at the pixel nearest to (u, v)[r, c] (float32, as the maps hold it), nan
    where that pixel is outside or not finite."""
    h, w = img.shape
    for r in prange(u.shape[0]):
        for c in range(u.shape[1]):
            xi, yi = _nearest_pixel(u[r, c], v[r, c], h, w)
            out[r, c] = np.float32(img[yi, xi]) if xi >= 0 and np.isfinite(img[yi, xi]) else np.nan


@njit(cache=True, parallel=True)
def camera_fields(depth, normal_rect, confidence, u, v, rect_R, out_depth, out_normal, out_conf):
    """A camera's maps from its sampled depth (camera z, nan = none) and the normal and confidence
    of the rectified pixel nearest to each of its pixels (u, v): depth, normal (rotated into the
    camera) and confidence (clipped to 0..1) where the depth is positive and the nearest pixel has
    both a normal and a confidence, 0 elsewhere. The normal and confidence are taken at float32
    precision, as the maps store them."""
    h, w = confidence.shape
    for r in prange(u.shape[0]):
        for c in range(u.shape[1]):
            out_depth[r, c] = 0.0
            out_conf[r, c] = 0.0
            out_normal[r, c, 0] = 0.0
            out_normal[r, c, 1] = 0.0
            out_normal[r, c, 2] = 0.0
            d = depth[r, c]
            if not (np.isfinite(d) and d > 0):
                continue
            xi, yi = _nearest_pixel(u[r, c], v[r, c], h, w)
            if xi < 0:
                continue
            n0 = normal_rect[yi, xi, 0]
            n1 = normal_rect[yi, xi, 1]
            n2 = normal_rect[yi, xi, 2]
            k = confidence[yi, xi]
            if not (np.isfinite(n0) and np.isfinite(n1) and np.isfinite(n2) and np.isfinite(k)):
                continue
            n0 = np.float64(np.float32(n0))
            n1 = np.float64(np.float32(n1))
            n2 = np.float64(np.float32(n2))
            k = np.float32(k)
            out_depth[r, c] = d
            for j in range(3):  # rectified -> camera: n @ rect_R
                out_normal[r, c, j] = n0 * rect_R[0, j] + n1 * rect_R[1, j] + n2 * rect_R[2, j]
            out_conf[r, c] = min(max(k, np.float32(0.0)), np.float32(1.0))


@njit(cache=True, inline="always")
def _fmin(a, b):
    """np.fmin: the smaller, the other where one is nan."""
    if a != a:
        return b
    if b != b:
        return a
    return a if a <= b else b


@njit(cache=True, inline="always")
def _differences(d, y, x, axis):
    """(forward, backward) differences of the map ``d`` at (y, x) along x (axis 0) or y (axis 1);
    nan where the neighbour lies outside the map (or either value is nan)."""
    h, w = d.shape
    ahead = np.nan
    behind = np.nan
    if axis == 0:
        if x + 1 < w:
            ahead = d[y, x + 1] - d[y, x]
        if x >= 1:
            behind = d[y, x] - d[y, x - 1]
    else:
        if y + 1 < h:
            ahead = d[y + 1, x] - d[y, x]
        if y >= 1:
            behind = d[y, x] - d[y - 1, x]
    return ahead, behind


@njit(cache=True, parallel=True)
def skew_errors(fit, out):
    """matcher.skew_error, compiled (the same arithmetic, bit for bit): per pixel the largest over
    the two axes of the smallest distance of the fitted warp from the disparity map's central,
    forward and backward differences; 0 where no axis has a neighbour."""
    h, w = fit.shape[:2]
    s = fit[:, :, 0]
    for y in prange(h):
        for x in range(w):
            e = np.nan
            for axis in range(2):
                warp = fit[y, x, 1 + axis]
                ahead, behind = _differences(s, y, x, axis)
                central = 0.5 * (ahead + behind)
                err = _fmin(abs(warp - central), _fmin(abs(warp - ahead), abs(warp - behind)))
                e = err if axis == 0 else -_fmin(-e, -err)  # np.fmax
            out[y, x] = e if np.isfinite(e) else 0.0


@njit(cache=True, parallel=True)
def slopes(d, gx, gy):
    """matcher._slopes, compiled (bit for bit): central differences of a disparity map along x and
    y, one-sided where one neighbour is missing, 0 where both are."""
    h, w = d.shape
    for y in prange(h):
        for x in range(w):
            for axis in range(2):
                ahead, behind = _differences(d, y, x, axis)
                both = 0.5 * (ahead + behind)
                g = both if np.isfinite(both) else (ahead if np.isfinite(ahead) else behind)
                if not np.isfinite(g):
                    g = 0.0
                if axis == 0:
                    gx[y, x] = g
                else:
                    gy[y, x] = g
