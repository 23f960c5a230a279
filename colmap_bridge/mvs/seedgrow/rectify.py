"""Rectification of any stereo pair so that epipolar lines become image columns.

Whatever the pair's orientation (vertical, horizontal, oblique), the rectified frame is turned
about its optical axis until the baseline runs along +y: the target sees a point ``disparity``
rows above the reference, and every kernel searches along columns only.

Rectified images use OpenCV's pixel convention (index = position); the workspace's COLMAP
intrinsics are shifted by half a pixel on the way in and the maps are expressed back in COLMAP's
dense convention on the way out (outputs.py).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ...workspace import View


@dataclass
class RectifiedPair:
    ref: View
    tgt: View
    K: np.ndarray  # shared rectified intrinsics (index convention)
    R_ref: np.ndarray  # rect_from_cam of each view; rect_from_world = R_x @ view.R
    R_tgt: np.ndarray
    baseline: float  # target centre minus reference centre along the rectified y axis (mm, > 0)
    ref_image: np.ndarray
    tgt_image: np.ndarray
    ref_valid: np.ndarray  # bool: the rectified pixel comes from inside the original image
    tgt_valid: np.ndarray

    @property
    def rect_from_world(self) -> np.ndarray:
        return self.R_ref @ self.ref.R

    @property
    def f(self) -> float:
        return float(self.K[1, 1])

    @property
    def shape(self) -> tuple[int, int]:
        return self.ref_image.shape

    def disparity_of_depth(self, z):
        """Rectified rows: a point at rectified depth z appears at y_tgt = y_ref - disparity."""
        return self.f * self.baseline / np.asarray(z, dtype=np.float64)

    def depth_of_disparity(self, d):
        return self.f * self.baseline / np.asarray(d, dtype=np.float64)

    def project_ref(self, X: np.ndarray) -> np.ndarray:
        """World points (N,3) -> rectified reference pixels (N,2) and rectified depth (N,)."""
        p = (X - self.ref.centre) @ self.rect_from_world.T
        uv = p @ self.K.T
        return uv[:, :2] / uv[:, 2:], p[:, 2]

    def project_tgt(self, X: np.ndarray) -> np.ndarray:
        p = (X - self.tgt.centre) @ self.rect_from_world.T
        uv = p @ self.K.T
        return uv[:, :2] / uv[:, 2:], p[:, 2]


def _turn_to_plus_y(b: np.ndarray) -> np.ndarray:
    """Rotation about the optical (z) axis taking the baseline's in-plane part (b_x, b_y) to
    (0, +|b|): the identity for a pair already rectified downwards."""
    angle = np.arctan2(b[0], b[1])  # angle from +y to b, counter-clockwise in the image plane
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rectify(ref: View, tgt: View) -> RectifiedPair:
    """Rectify a pair of any orientation with cv2.stereoRectify (rotations), turned so that the
    baseline runs along the rectified +y axis, and a shared pinhole that keeps the original
    resolution and every pixel of both images."""
    R = tgt.R @ ref.R.T
    T = tgt.t - R @ ref.t
    h, w = ref.image.shape
    zero = np.zeros(5)
    if np.linalg.norm(tgt.centre - ref.centre) < 1e-9:
        raise ValueError(f"{ref.camera}/{tgt.camera}: the two cameras have the same centre (no baseline)")
    R1, R2, *_ = cv2.stereoRectify(ref.K_index, zero, tgt.K_index, zero, (w, h), R, T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=-1)
    # stereoRectify puts the baseline on the x axis (horizontal pairs) or the y axis, either sign;
    # one turn of both frames makes every pair look like a downward vertical one
    turn = _turn_to_plus_y(R1 @ ref.R @ (tgt.centre - ref.centre))
    R1, R2 = turn @ R1, turn @ R2
    f = float(np.mean([ref.K[0, 0], ref.K[1, 1], tgt.K[0, 0], tgt.K[1, 1]]))
    # Frame both images' corners, so no matchable pixel is cropped.
    corners = []
    for view, Rr in ((ref, R1), (tgt, R2)):
        vh, vw = view.image.shape
        c = np.array([[0, 0, 1], [vw - 1, 0, 1], [0, vh - 1, 1], [vw - 1, vh - 1, 1]], float)
        rays = (Rr @ np.linalg.inv(view.K_index) @ c.T).T
        corners.append(f * rays[:, :2] / rays[:, 2:])
    corners = np.concatenate(corners)
    # the frame starts exactly at the outermost corner (not at a whole pixel before it): where the
    # rectifying rotation only turns the image by a multiple of 90 degrees (a pair rectified
    # already, any way up) the pixels land on pixels and the images are copied, not interpolated
    lo, hi = corners.min(0), corners.max(0)
    K = np.array([[f, 0, -lo[0]], [0, f, -lo[1]], [0, 0, 1.0]])
    size = (int(np.ceil(hi[0] - lo[0] - 1e-6)) + 1, int(np.ceil(hi[1] - lo[1] - 1e-6)) + 1)
    images, valids = [], []
    for view, Rr in ((ref, R1), (tgt, R2)):
        mx, my = cv2.initUndistortRectifyMap(view.K_index, zero, Rr, K, size, cv2.CV_32FC1)
        images.append(cv2.remap(view.image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0))
        vh, vw = view.image.shape
        # a hair of tolerance: a pixel mapped onto itself may land 1e-6 past the last row or column
        tol = 1e-3
        valids.append((mx >= -tol) & (my >= -tol) & (mx <= vw - 1 + tol) & (my <= vh - 1 + tol))
    baseline = float((R1 @ ref.R @ (tgt.centre - ref.centre))[1])
    return RectifiedPair(ref, tgt, K, R1, R2, baseline, images[0], images[1], valids[0], valids[1])
