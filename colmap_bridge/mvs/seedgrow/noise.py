"""The image noise the matcher's thresholds are measured in, estimated from the images themselves.

The chi-squared limits and the texture floor are in units of the image noise sigma, so they mean
the same on a bright synthetic capture, a real camera's images and a dark, underexposed object.
"""
from __future__ import annotations

import cv2
import numpy as np

# The 3x3 kernel is orthogonal to any locally linear intensity (Immerkaer 1996, "Fast noise
# variance estimation"); on white noise of sigma s its response has sigma 6 s.
_KERNEL = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float64)


def noise_sigma(image: np.ndarray, valid: np.ndarray | None = None, background: float = -1.0) -> float:
    """Noise sigma (grey levels) of an image: the median absolute response of a kernel blind to
    linear shading, over valid pixels brighter than ``background`` whose whole 3x3 is such, turned
    into a Gaussian sigma. The median keeps edges and texture (a minority of large responses) from
    counting as noise; on textured images it still errs high, which makes the thresholds lenient
    in step with the interpolation error a fit leaves on fine texture. Never below a quarter of a
    grey level (quantisation)."""
    img = np.asarray(image, np.float64)
    use = img > background
    if valid is not None:
        use &= valid
    use = cv2.erode(use.astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0
    if use.sum() < 100:
        return 1.0
    response = np.abs(cv2.filter2D(img, -1, _KERNEL, borderType=cv2.BORDER_REPLICATE))[use]
    return max(float(np.median(response)) / 0.6745 / 6.0, 0.25)


MIN_SEEDS = 10  # fewer fitted seeds than this say too little about the residual


def residual_sigma(chi2_raw: np.ndarray, samples: int) -> float | None:
    """The noise sigma the seeds' own least-squares residuals imply (grey levels), or None with
    fewer than MIN_SEEDS fits. A fit of ``samples`` samples and 5 unknowns leaves a residual whose
    sum of squares (chi2_raw, in one image's noise units: kernels.lsm) is about (samples - 5)
    sigma^2 where the patches differ by noise alone; the median over the seeds, which correlate
    best, also holds what the images add beyond noise (interpolation, sampling, non-Lambertian
    shading), so the chi-squared limits judge a fit against the residual a good match has in
    these images rather than against a noise figure assumed for every camera."""
    chi2_raw = np.asarray(chi2_raw, np.float64)
    chi2_raw = chi2_raw[np.isfinite(chi2_raw)]
    if len(chi2_raw) < MIN_SEEDS:
        return None
    return max(float(np.sqrt(np.median(chi2_raw) / (samples - 5))), 0.25)
