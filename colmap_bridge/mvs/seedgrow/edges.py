"""Competition at depth edges: the grown map's pixels near a disparity jump re-tested against the
surface on the jump's other side, with a window that reaches no further than the pixel's own
neighbourhood.

Why: growth matches each pixel with a patch several pixels wide; near a depth edge that patch
straddles both surfaces and the better textured one (mostly the nearer) wins it, so the nearer
surface spills over the edge by up to the patch radius ("foreground fattening"). Both matching
directions fatten alike, so the left-right check cannot see it. Between two known surface
hypotheses (the pixel's own and the neighbour's across the jump, each a plane: disparity and its
gradients), small windows decide reliably where they could not search the whole range: each
hypothesis is judged by the best small window that contains the pixel (shiftable windows), and a
pixel by an edge has one on its own side, where the right surface fits to the noise and the
wrong one does not. Pixels that change surface are then polished and checked as all others.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..kernel import spread_step

# both tests of the competition (the own plane fits worse than the noise explains; the other
# fits better than a tie would) at their 90 % one-sided level: a wrong switch costs the pixel's
# disparity, a missed one leaves the fattening as it was
Z = 1.28


def jump_pixels(disparity: np.ndarray, max_step: float, missing_is_jump: bool = False) -> np.ndarray:
    """Grown pixels with a 4-neighbour whose disparity differs by more than ``max_step`` (the
    growth's own continuity limit: it never links such neighbours, so each side of the jump
    was grown from its own surface); ``missing_is_jump``: a neighbour without a disparity counts too."""
    edge = np.zeros(disparity.shape, bool)
    with np.errstate(invalid="ignore"):
        for axis in (0, 1):
            step = np.abs(np.diff(disparity, axis=axis))
            jump = ~(step <= max_step) if missing_is_jump else step > max_step
            if axis == 0:
                edge[1:] |= jump
                edge[:-1] |= jump
            else:
                edge[:, 1:] |= jump
                edge[:, :-1] |= jump
    return edge


@njit(cache=True)
def _shifted_cost(A, B, vA, vB, x, y, s, sx, sy, gain, r, bg, a, b, ok):
    """(centred, least) mean squared residual of the plane hypothesis s + sx*u + sy*v over the
    (2r+1)^2 window centred at (x, y) and over every such window that contains it (shiftable
    windows), each window's means removed (offset) and the target scaled by ``gain``; inf for a
    window without half its samples usable (outside either image, or backdrop <= ``bg``).
    ``a``, ``b``, ``ok``: scratch arrays of (4r+1)^2 samples."""
    h = B.shape[0]
    R = 2 * r
    side = 2 * R + 1
    for v in range(-R, R + 1):
        ya = y + v
        for u in range(-R, R + 1):
            xa = x + u
            k = (v + R) * side + (u + R)
            ok[k] = False
            if not (0 <= xa < A.shape[1] and 0 <= ya < A.shape[0]) or not vA[ya, xa]:
                continue
            yb = ya - (s + sx * u + sy * v)
            if yb < 0.0 or yb >= h - 1:
                continue
            y0 = int(yb)
            if not vB[y0, xa] or not vB[y0 + 1, xa]:
                continue
            t = yb - y0
            av = A[ya, xa]
            bv = B[y0, xa] * (1.0 - t) + B[y0 + 1, xa] * t
            if av <= bg or bv <= bg:
                continue
            a[k] = av
            b[k] = bv
            ok[k] = True
    best = np.inf
    centre = np.inf
    full = (2 * r + 1) ** 2
    for oy in range(-r, r + 1):
        for ox in range(-r, r + 1):
            sa = 0.0
            sb = 0.0
            saa = 0.0
            sbb = 0.0
            sab = 0.0
            m = 0
            for v in range(oy - r, oy + r + 1):
                for u in range(ox - r, ox + r + 1):
                    k = (v + R) * side + (u + R)
                    if not ok[k]:
                        continue
                    m += 1
                    sa += a[k]
                    sb += b[k]
                    saa += a[k] * a[k]
                    sbb += b[k] * b[k]
                    sab += a[k] * b[k]
            if 2 * m < full:
                continue
            ssd = (saa - sa * sa / m) - 2.0 * gain * (sab - sa * sb / m) + gain * gain * (sbb - sb * sb / m)
            if ox == 0 and oy == 0:
                centre = ssd / m
            if ssd / m < best:
                best = ssd / m
    return centre, best


@njit(cache=True, parallel=True)
def compete(A, B, vA, vB, fit, level, levels, edge, max_step, r, bg, limit, ratio, out):
    """For every grown pixel within its own patch radius (its growth level's) of a jump pixel
    (``edge``) whose plane, extrapolated to it, differs from its disparity by more than
    ``max_step``, and whose own plane fits the (2r+1)^2 window centred on it worse than ``limit``
    (1 + gain^2): the nearest such plane below and the nearest above its disparity compete with its
    own (_shifted_cost); one wins when its cost times ``ratio`` is below the own one's.
    ``out`` (a copy of ``fit``) receives, at pixels that switch, the winning neighbour's plane
    extrapolated to them (disparity) and its gradients, gain, chi-squared and correlation."""
    h, w = fit.shape[:2]
    spread = spread_step(h)
    side = 4 * r + 1
    for i_ in prange(h):
        y = (i_ * spread) % h
        sa_ = np.empty(side * side)
        sb_ = np.empty(side * side)
        ok_ = np.empty(side * side, np.bool_)
        for x in range(w):
            s = fit[y, x, 0]
            if not np.isfinite(s):
                continue
            lv = level[y, x]
            R = levels[lv, 0] * levels[lv, 1]
            best_lo = -1
            best_hi = -1
            d_lo = 1 << 30
            d_hi = 1 << 30
            p_lo = 0.0
            p_hi = 0.0
            for qy in range(max(0, y - R), min(h, y + R + 1)):
                for qx in range(max(0, x - R), min(w, x + R + 1)):
                    if not edge[qy, qx]:
                        continue
                    pred = fit[qy, qx, 0] + fit[qy, qx, 1] * (x - qx) + fit[qy, qx, 2] * (y - qy)
                    d2 = (qx - x) * (qx - x) + (qy - y) * (qy - y)
                    if pred < s - max_step and d2 < d_lo:
                        d_lo, best_lo, p_lo = d2, qy * w + qx, pred
                    elif pred > s + max_step and d2 < d_hi:
                        d_hi, best_hi, p_hi = d2, qy * w + qx, pred
            if best_lo < 0 and best_hi < 0:
                continue
            g = fit[y, x, 3]
            centre, cost = _shifted_cost(A, B, vA, vB, x, y, s, fit[y, x, 1], fit[y, x, 2], g, r, bg, sa_, sb_, ok_)
            if centre <= limit * (1.0 + g * g):
                continue
            win = -1
            win_s = s
            for k in range(2):
                q = best_lo if k == 0 else best_hi
                if q < 0:
                    continue
                qy = q // w
                qx = q - qy * w
                pred = p_lo if k == 0 else p_hi
                c = _shifted_cost(A, B, vA, vB, x, y, pred, fit[qy, qx, 1], fit[qy, qx, 2], fit[qy, qx, 3], r, bg,
                                  sa_, sb_, ok_)[1]
                if c * ratio < cost:
                    cost, win, win_s = c * ratio, q, pred
            if win >= 0:
                qy = win // w
                qx = win - qy * w
                out[y, x, 0] = win_s
                out[y, x, 1] = fit[qy, qx, 1]
                out[y, x, 2] = fit[qy, qx, 2]
                out[y, x, 3] = fit[qy, qx, 3]
                out[y, x, 4] = fit[qy, qx, 4]
                out[y, x, 5] = fit[qy, qx, 5]


def compete_at_edges(A, B, vA, vB, fit: np.ndarray, level: np.ndarray, levels: np.ndarray, max_step: float,
                     radius: int, bg: float, noise: float, z: float = Z) -> tuple[np.ndarray, int]:
    """The grown ``fit`` (rectified: reference (x, y) matches target (x, y - s)) with the pixels by
    depth edges decided between the surfaces on either side (``compete``, windows of radius
    ``radius``); returns (new fit, pixels that changed surface).

    A depth edge is a jump of more than 2 ``max_step`` between 4-neighbours: growth moves at most
    ``max_step`` from a neighbour's prediction, so two fronts of one surface that meet differ by
    at most twice that; more, and the two sides were grown from different surfaces. ``noise``:
    the pair's noise sigma (grey levels); ``z``: the one-sided normal quantile of both tests."""
    jump = 2.0 * max_step
    edge = jump_pixels(fit[..., 0], jump)
    k = (2 * radius + 1) ** 2 - 1
    # the other surface must fit better than a tie between two equally good hypotheses would
    # (the log of a ratio of two such mean squares has a standard deviation of about sqrt(4 / k))
    ratio = float(np.exp(z * np.sqrt(4.0 / k)))
    # the own plane is re-tested only where it fits worse than the noise explains: the z-quantile
    # of chi-squared with k degrees of freedom (Wilson-Hilferty), per sample, in one image's noise
    # variance (the kernel scales it by 1 + gain^2)
    limit = noise ** 2 * (1 - 2 / (9 * k) + z * np.sqrt(2 / (9 * k))) ** 3 * k / (k + 1)
    out = fit.copy()
    if edge.any():
        compete(A, B, vA, vB, fit, level.astype(np.int8), levels, edge, jump, radius, bg, limit, ratio, out)
    changed = int(np.sum(np.isfinite(fit[..., 0]) & (out[..., 0] != fit[..., 0])))
    return out, changed
