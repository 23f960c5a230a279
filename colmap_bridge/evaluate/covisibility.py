"""Which ground-truth pixels another camera also sees (the pixels a matcher can be asked to get)."""
from __future__ import annotations

import numpy as np

from ..calibration.camera import CalibratedCamera


def covisible(camera: CalibratedCamera, depth: np.ndarray, others: list[tuple[CalibratedCamera, np.ndarray]], *,
              pixel_offset: float = 0.0, relative_tolerance: float = 0.002) -> np.ndarray:
    """(H, W) bool: pixels with ground truth whose surface point is visible in at least one of ``others``.

    ``depth`` is the camera's ground-truth depth; each other camera comes with its own
    ground-truth depth (same pixel convention), used as a z-buffer for the visibility test.
    """
    h, w = depth.shape
    rows, cols = np.nonzero(depth > 0)
    uv = np.stack([cols + pixel_offset, rows + pixel_offset], axis=1)
    rays = np.hstack([camera.pixels_to_normalized(uv), np.ones((len(uv), 1))])
    pts = (rays * depth[rows, cols, None] - camera.translation) @ camera.rotation  # world
    seen = np.zeros(len(pts), dtype=bool)
    for other, other_depth in others:
        puv, z = other.project(pts)
        c = np.floor(puv[:, 0] - pixel_offset + 0.5).astype(int)
        r = np.floor(puv[:, 1] - pixel_offset + 0.5).astype(int)
        inside = (z > 0) & (c >= 0) & (r >= 0) & (c < other_depth.shape[1]) & (r < other_depth.shape[0])
        zb = np.zeros(len(pts))
        zb[inside] = other_depth[r[inside], c[inside]]
        seen |= inside & (zb > 0) & (np.abs(zb - z) <= relative_tolerance * z)
    out = np.zeros((h, w), dtype=bool)
    out[rows, cols] = seen
    return out
