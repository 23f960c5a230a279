"""Rotations as the calibration formats store them."""
from __future__ import annotations

import numpy as np


def tsai_rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    """cam_from_world rotation of Willson's Tsai code: ``Rz(rz) @ Ry(ry) @ Rx(rx)`` (radians)."""
    sa, ca = np.sin(rx), np.cos(rx)
    sb, cb = np.sin(ry), np.cos(ry)
    sg, cg = np.sin(rz), np.cos(rz)
    return np.array(
        [
            [cb * cg, cg * sa * sb - ca * sg, sa * sg + ca * cg * sb],
            [cb * sg, sa * sb * sg + ca * cg, ca * sb * sg - cg * sa],
            [-sb, cb * sa, ca * cb],
        ]
    )


def tsai_angles(rotation: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`tsai_rotation` (Ry in [-pi/2, pi/2])."""
    r = np.asarray(rotation, dtype=np.float64)
    ry = float(np.arctan2(-r[2, 0], np.hypot(r[0, 0], r[1, 0])))
    rx = float(np.arctan2(r[2, 1], r[2, 2]))
    rz = float(np.arctan2(r[1, 0], r[0, 0]))
    return rx, ry, rz


def rotation_defect(rotation: np.ndarray) -> tuple[float, float]:
    """(max |R^T R - I|, det R): how far a matrix is from a proper rotation."""
    r = np.asarray(rotation, dtype=np.float64)
    return float(np.abs(r.T @ r - np.eye(3)).max()), float(np.linalg.det(r))


# Real calibration files print rotations to 8-17 digits; Middlebury's are orthonormal to ~1e-6.
ORTHONORMAL_TOLERANCE = 1e-4


def nearest_rotation(rotation: np.ndarray) -> np.ndarray:
    """The proper rotation closest to a nearly orthonormal matrix (polar decomposition)."""
    u, _, vt = np.linalg.svd(np.asarray(rotation, dtype=np.float64))
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    return r


def check_rotation(rotation: np.ndarray, tolerance: float = ORTHONORMAL_TOLERANCE) -> str | None:
    """A reason the matrix is not a rotation, or None."""
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape != (3, 3):
        return f"expected a 3x3 matrix, got shape {r.shape}"
    if not np.all(np.isfinite(r)):
        return "contains NaN or infinite values"
    ortho, det = rotation_defect(r)
    if ortho > tolerance:
        return f"not orthonormal (max |R^T R - I| = {ortho:.3g}, expected <= {tolerance:g})"
    if det < 0:
        return f"a reflection, not a rotation (det = {det:.6f}, expected +1)"
    return None
