"""Error pictures: a depth map's |error| over the image, a cloud's distances seen from the front."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .. import atomic


def colourise(error: np.ndarray, valid: np.ndarray, max_mm: float) -> np.ndarray:
    """(H, W) errors -> BGR uint8, blue 0 to red ``max_mm``; black where invalid."""
    v = np.clip(np.nan_to_num(error) / max_mm, 0, 1)
    img = cv2.applyColorMap((v * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    img[~valid] = 0
    return img


def depth_heatmap(path: str | Path, depth: np.ndarray, gt: np.ndarray, max_mm: float = 1.0) -> Path:
    valid = (depth > 0) & (gt > 0)
    img = _legend(colourise(np.abs(depth - gt), valid, max_mm), max_mm)
    return atomic.write_bytes(path, cv2.imencode(".png", img)[1].tobytes())


def _legend(img: np.ndarray, max_mm: float) -> np.ndarray:
    bar = cv2.applyColorMap(np.tile(np.linspace(0, 255, img.shape[1]).astype(np.uint8), (16, 1)), cv2.COLORMAP_TURBO)
    text = np.zeros((22, img.shape[1], 3), np.uint8)
    cv2.putText(text, "0 mm", (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    label = f">= {max_mm:g} mm"
    (width, _), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
    cv2.putText(text, label, (img.shape[1] - width - 4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return np.vstack([img, bar, text])


def cloud_heatmap(path: str | Path, points: np.ndarray, distances: np.ndarray, max_mm: float = 1.0,
                  size: int = 800) -> Path:
    """Front view (x right, y up) of the points coloured by distance, the nearest point on top.

    Points are binned on a grid as fine as their density allows (about one point per cell),
    then scaled up, so sparse and dense clouds both read as surfaces.
    """
    p = np.asarray(points)
    lo, hi = p[:, :2].min(axis=0), p[:, :2].max(axis=0)
    cells = int(np.clip(np.sqrt(len(p)) * 1.2, 32, size))
    scale = (cells - 1) / max(float(np.max(hi - lo)), 1e-9)
    col = ((p[:, 0] - lo[0]) * scale).astype(int)
    row = ((hi[1] - p[:, 1]) * scale).astype(int)
    order = np.argsort(p[:, 2])  # far first: later (nearer) points overwrite
    err = np.full((row.max() + 1, col.max() + 1), np.nan)
    err[row[order], col[order]] = distances[order]
    img = colourise(err, np.isfinite(err), max_mm)
    factor = size / max(img.shape[:2])
    img = cv2.resize(img, (max(1, round(img.shape[1] * factor)), max(1, round(img.shape[0] * factor))),
                     interpolation=cv2.INTER_NEAREST)
    return atomic.write_bytes(path, cv2.imencode(".png", _legend(img, max_mm))[1].tobytes())
