"""Find the rendered calibration markers: sub-pixel centroids of the bright blobs."""
from __future__ import annotations

import cv2
import numpy as np


def detect_markers(image: np.ndarray, threshold: float = 0.05) -> np.ndarray:
    """(K, 2) intensity-weighted blob centroids in COLMAP pixels (top-left pixel centre at 0.5, 0.5)."""
    img = image.astype(np.float64)
    img = img / img.max()
    n, labels, stats, _ = cv2.connectedComponentsWithStats((img > threshold).astype(np.uint8), connectivity=8)
    out = []
    for k in range(1, n):
        x, y, w, h = stats[k, :4]
        # weigh the whole neighbourhood, not just the thresholded core, so the faint rim counts
        x0, y0 = max(x - 2, 0), max(y - 2, 0)
        patch = img[y0:y + h + 2, x0:x + w + 2]
        rows, cols = np.mgrid[y0:y0 + patch.shape[0], x0:x0 + patch.shape[1]]
        total = patch.sum()
        out.append([(patch * cols).sum() / total + 0.5, (patch * rows).sum() / total + 0.5])
    return np.array(out).reshape(-1, 2)


def match(detected: np.ndarray, projected: np.ndarray, max_px: float = 2.0) -> np.ndarray:
    """Distance from each projected marker to its nearest detection, NaN when none is within max_px."""
    if len(detected) == 0:
        return np.full(len(projected), np.nan)
    d = np.linalg.norm(projected[:, None] - detected[None], axis=2).min(axis=1)
    return np.where(d <= max_px, d, np.nan)
