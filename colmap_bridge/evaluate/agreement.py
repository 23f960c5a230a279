"""Agreement between depth maps of neighbouring views: a check that needs no ground truth."""
from __future__ import annotations

import numpy as np


def neighbour_agreement(depth: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray,
                        other_depth: np.ndarray, K_other: np.ndarray, R_other: np.ndarray, t_other: np.ndarray,
                        relative_tolerance: float = 0.01) -> tuple[float, int]:
    """Share of valid pixels whose back-projection lands, in the other view, on a valid depth within
    ``relative_tolerance`` of its own depth there; and how many pixels landed on a valid depth.

    Maps follow COLMAP's dense convention (pixel (col, row) is the ray K^-1 (col, row, 1)); poses are
    cam_from_world.
    """
    rows, cols = np.nonzero(depth > 0)
    rays = np.stack([cols, rows, np.ones_like(cols)], axis=1) @ np.linalg.inv(K).T
    world = (rays * depth[rows, cols, None] - t) @ R
    cam = world @ R_other.T + t_other
    z = cam[:, 2]
    uv = cam[:, :2] / z[:, None] * np.diag(K_other)[:2] + K_other[:2, 2]
    c, r = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    h, w = other_depth.shape
    inside = (z > 0) & (c >= 0) & (r >= 0) & (c < w) & (r < h)
    d_other = np.zeros(len(z))
    d_other[inside] = other_depth[r[inside], c[inside]]
    landed = inside & (d_other > 0)
    agree = landed & (np.abs(d_other - z) <= relative_tolerance * z)
    return (float(agree.sum() / landed.sum()) if landed.any() else 0.0), int(landed.sum())
