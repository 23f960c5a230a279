"""Scores against the weak truth a real capture may come with instead of a mesh: a bounding box of the
object (Middlebury's rings give one in their README), and the object's foreground in each image (a
dark backdrop: the pixels brighter than a threshold).

The box share says how much of a cloud is the object and not floaters; the foreground coverage says
how much of the object the cloud covers, per image: a foreground pixel is covered when a fused point
that faces the camera projects within one pixel of it (so the figure does not depend on whether the
cloud is denser or sparser than the image's pixels).
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..calibration.camera import CalibratedCamera


def box_share(points: np.ndarray, lo, hi, margin_mm: float = 0.0) -> float:
    """Share of ``points`` (N, 3) inside the box ``lo``..``hi`` grown by ``margin_mm`` on every side."""
    if len(points) == 0:
        return 0.0
    lo, hi = np.asarray(lo, float) - margin_mm, np.asarray(hi, float) + margin_mm
    return float(np.all((points >= lo) & (points <= hi), axis=1).mean())


def foreground(image_path: str | Path, threshold: float) -> np.ndarray:
    """(H, W) bool: pixels whose luminance, on a 0..1 scale, is above ``threshold``."""
    img = cv2.imread(str(image_path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"{image_path}: not an image OpenCV can read")
    scale = float(np.iinfo(img.dtype).max) if np.issubdtype(img.dtype, np.integer) else 1.0
    if img.ndim == 3:
        img = cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2GRAY) if img.dtype == np.uint8 else \
            img[..., :3] @ np.array([0.114, 0.587, 0.299])
    return img.astype(np.float64) / scale > threshold


def foreground_coverage(camera: CalibratedCamera, mask: np.ndarray, points: np.ndarray,
                        normals: np.ndarray | None = None) -> float:
    """Share of ``mask``'s pixels (H, W) within one pixel of a point of ``points`` (N, 3, world mm) that lies in
    front of ``camera`` and, with ``normals``, faces it (so the object's far side covers nothing)."""
    h, w = mask.shape
    if not mask.any():
        return float("nan")
    uv, z = camera.project(points)
    keep = (z > 0) & np.all(np.isfinite(uv), axis=1)
    if normals is not None:
        keep &= np.sum(normals * (camera.center - points), axis=1) > 0
    px = np.floor(uv[keep]).astype(np.int64)  # pixel (i, j) spans [i, i + 1) in COLMAP's convention
    inside = (px[:, 0] >= 0) & (px[:, 1] >= 0) & (px[:, 0] < w) & (px[:, 1] < h)
    hit = np.zeros((h, w), np.uint8)
    hit[px[inside, 1], px[inside, 0]] = 1
    hit = cv2.dilate(hit, np.ones((3, 3), np.uint8)) > 0
    return float((hit & mask).sum() / mask.sum())
