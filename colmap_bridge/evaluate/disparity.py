"""Two-view scores against ground-truth disparity (a rectified pair's left view): density and bad-2,
over every ground-truth pixel and over the pixels both views see."""
from __future__ import annotations

import numpy as np

BAD_PX = 2.0


def nonoccluded(gt: np.ndarray) -> np.ndarray:
    """Left pixels the right view sees: known (``gt`` > 0), landing inside the right image, and not hidden by a
    pixel further right in the row whose larger disparity lands it at or left of them in the right image
    (x_right = x_left - d)."""
    h, w = gt.shape
    xr = np.arange(w)[None, :] - gt
    later = np.where(gt > 0, xr, np.inf)
    # the smallest right-image position of any known pixel to the right (reverse running minimum)
    right_min = np.minimum.accumulate(later[:, ::-1], axis=1)[:, ::-1]
    hidden = np.zeros_like(gt, bool)
    hidden[:, :-1] = right_min[:, 1:] <= xr[:, :-1]  # landing on the same spot: the nearer one is seen
    return (gt > 0) & (xr >= 0) & ~hidden


def density_bad(disparity: np.ndarray, gt: np.ndarray, mask: np.ndarray, bad_px: float = BAD_PX) -> tuple[float, float]:
    """(density, bad-2) over ``mask``: share of its pixels with an estimate (finite, > 0), and share of those
    estimates more than ``bad_px`` from the truth."""
    est = mask & np.isfinite(disparity) & (disparity > 0)
    bad = est & (np.abs(disparity - gt) > bad_px)
    return float(est.sum() / max(mask.sum(), 1)), float(bad.sum() / max(est.sum(), 1))
