"""Compiled replacements of numpy/OpenCV steps of seed-and-grow give what those steps gave: the
nearest-pixel look-up picks the pixel cv2.remap's INTER_NEAREST picks (halves and the border
included); the skew error and the disparity slopes equal the numpy formulations, bit for bit."""
from __future__ import annotations

import cv2
import numpy as np

from colmap_bridge.mvs.seedgrow import kernels
from colmap_bridge.mvs.seedgrow.matcher import _slopes, skew_error


def test_nearest_picks_the_pixel_cv2_remap_picks():
    rng = np.random.default_rng(3)
    img = rng.uniform(-5, 5, (40, 50))
    img[rng.uniform(size=img.shape) < 0.1] = np.nan
    u = rng.uniform(-3, 53, (60, 70)).astype(np.float32)
    v = rng.uniform(-3, 43, (60, 70)).astype(np.float32)
    # exact halves (rounded to even by cv2's float maps) and the last pixel's edge
    u[:10] = np.round(u[:10]) + 0.5
    v[10:20] = np.round(v[10:20]) + 0.5
    u[20, :5], v[20, :5] = [-0.5, 49.5, 49.49, -0.51, 0.5], [39.5, -0.5, 39.49, 0.0, 0.5]
    out = np.empty(u.shape, np.float32)
    kernels.nearest(img, u, v, out)
    finite = np.isfinite(img)
    val = cv2.remap(np.where(finite, img, 0).astype(np.float32), u, v, cv2.INTER_NEAREST,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    ok = cv2.remap(finite.astype(np.float32), u, v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                   borderValue=0) > 0.5
    expected = np.where(ok, val, np.nan)
    np.testing.assert_array_equal(out, expected)
    assert np.isfinite(out).sum() > 2000 and np.isnan(out).sum() > 300


def _maps(seed: int):
    rng = np.random.default_rng(seed)
    fit = rng.normal(0, 1, (37, 41, 6)).cumsum(0).cumsum(1) * 0.05
    fit[rng.uniform(size=fit.shape[:2]) < 0.3, 0] = np.nan  # holes, isolated pixels, edges
    fit[5:9, :, 0] = np.nan
    fit[:, 20, 0] = np.nan
    return fit




# the numpy formulations the kernels replaced
def skew_error_reference(fit: np.ndarray) -> np.ndarray:
    """How far each fitted patch warp (sx, sy) is from the disparity gradient of the refined map
    around it (px/px): a correct match on a smooth surface warps its patch as its neighbours say."""
    s = fit[..., 0]
    errs = []
    for axis, warp in ((1, fit[..., 1]), (0, fit[..., 2])):
        # one-sided differences on each side: at a depth edge the pixel's own surface lies on one
        # side only, and a central difference across the edge would condemn a correct match
        ahead = np.full(s.shape, np.nan)
        behind = np.full(s.shape, np.nan)
        if axis == 1:
            ahead[:, :-1] = s[:, 1:] - s[:, :-1]
            behind[:, 1:] = s[:, 1:] - s[:, :-1]
        else:
            ahead[:-1] = s[1:] - s[:-1]
            behind[1:] = s[1:] - s[:-1]
        central = 0.5 * (ahead + behind)
        err = np.fmin(np.abs(warp - central), np.fmin(np.abs(warp - ahead), np.abs(warp - behind)))
        errs.append(err)
    err = np.fmax(errs[0], errs[1])
    # pixels without a neighbour on an axis are judged by the other axis alone
    return np.where(np.isfinite(err), err, 0.0)


def slopes_reference(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of a disparity map along x and y (one-sided at its edge, 0 alone)."""
    out = []
    for axis in (1, 0):
        ahead = np.full(d.shape, np.nan)
        behind = np.full(d.shape, np.nan)
        diff = np.diff(d, axis=axis)
        if axis == 1:
            ahead[:, :-1], behind[:, 1:] = diff, diff
        else:
            ahead[:-1], behind[1:] = diff, diff
        both = 0.5 * (ahead + behind)
        out.append(np.nan_to_num(np.where(np.isfinite(both), both, np.where(np.isfinite(ahead), ahead, behind))))
    return out[0], out[1]


def test_skew_error_and_slopes_equal_the_numpy_formulation():
    for seed in range(3):
        fit = _maps(seed)
        np.testing.assert_array_equal(skew_error(fit), skew_error_reference(fit))
        for got, want in zip(_slopes(fit[..., 0]), slopes_reference(fit[..., 0])):
            np.testing.assert_array_equal(got, want)
        assert (skew_error(fit) > 0).mean() > 0.5
