"""An image's own noise level, so that texture thresholds follow the capture instead of grey levels.

A dark or low-contrast capture has the same sensor noise as a bright one but a fraction of the
signal: a fixed intensity threshold calls most of a dark object flat. Thresholds in units of the
image's noise keep their meaning at any exposure.
"""
from __future__ import annotations

import cv2
import numpy as np

# the second difference in x and y (Immerkaer 1996): flat to planar intensity, so image content
# that is locally linear does not count as noise; its response to white noise of std s has std 6 s
_LAPLACE_DIFF = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], dtype=np.float32)
_GAUSS_MAD = 1.4826  # std of a normal distribution / median absolute deviation


def image_noise(image: np.ndarray, levels: int = 255) -> float:
    """Standard deviation of the image's pixel noise, in the image's units.

    ``image`` is grey with values in 0..1 quantised to ``levels`` steps. Pixels next to a clipped
    value (0 or 1) are left out: clipping hides noise. The median absolute response makes the
    estimate robust to edges and texture. Never below the quantisation noise.
    """
    img = np.asarray(image, dtype=np.float32)
    response = cv2.filter2D(img, -1, _LAPLACE_DIFF, borderType=cv2.BORDER_REFLECT)
    step = 1.0 / levels
    unclipped = ((img > 0.5 * step) & (img < 1 - 0.5 * step)).astype(np.uint8)
    unclipped = cv2.erode(unclipped, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0
    floor = step / np.sqrt(12.0)
    if unclipped.sum() < 64:  # too few pixels to tell
        return float(floor)
    # the response of an image quantised to 1 / levels is quantised to 1 / levels too
    sigma = _GAUSS_MAD * _lattice_median(np.abs(response[unclipped]), step) / 6.0
    return max(sigma, float(floor))


def _lattice_median(values: np.ndarray, step: float) -> float:
    """Median of values that may sit on a lattice of spacing ``step`` (quantised images give integer
    responses): ties at the median are spread over their lattice cell, so a dark image's estimate
    is not rounded to a whole grey level."""
    m = float(np.median(values))
    below = np.count_nonzero(values < m - 0.25 * step)
    ties = np.count_nonzero(np.abs(values - m) <= 0.25 * step)
    if ties < 2:
        return m
    return m - 0.5 * step + step * (0.5 * len(values) - below) / ties


def bright_level(image: np.ndarray) -> float:
    """The image's bright level: its 99.5th percentile, in the image's units (never zero).

    Intensity scales (the bilateral weights of PatchMatch) taken as a fraction of it mean the same
    at any exposure; half a percent of clipped highlights or hot pixels cannot move it.
    """
    return max(float(np.percentile(image, 99.5)), 1.0 / 255.0)
