"""Pinhole cameras as plain arrays: what the volume stages need from a calibrated view.

The volume stages work on undistorted images (the dense workspace's), so a camera is its
intrinsic matrix ``K``, its pose ``R``, ``t`` (cam_from_world, ``x_cam = R x + t``, mm) and its
image size. Pixels follow COLMAP: the centre of the top-left pixel is (0.5, 0.5).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    K: np.ndarray = field(repr=False)
    R: np.ndarray = field(repr=False)
    t: np.ndarray = field(repr=False)
    width: int
    height: int
    name: str = ""

    def __post_init__(self):
        for key, shape in (("K", (3, 3)), ("R", (3, 3)), ("t", (3,))):
            value = np.asarray(getattr(self, key), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"camera {self.name!r}: {key} must have shape {shape}, got {value.shape}")
            object.__setattr__(self, key, value)
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"camera {self.name!r}: image size {self.width}x{self.height} must be positive")

    @classmethod
    def from_calibrated(cls, camera) -> "PinholeCamera":
        """From a :class:`~colmap_bridge.calibration.camera.CalibratedCamera`; its distortion is ignored,
        so give it the undistorted camera."""
        return cls(K=camera.K, R=camera.rotation, t=camera.translation, width=camera.width,
                   height=camera.height, name=camera.name)

    @property
    def centre(self) -> np.ndarray:
        return -self.R.T @ self.t

    @property
    def focal(self) -> float:
        """The larger focal length (px): pixel distances turned into millimetres with it are never too long."""
        return float(max(self.K[0, 0], self.K[1, 1]))

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) world mm -> ((N, 2) pixels, (N,) depth along the optical axis, mm)."""
        pc = np.asarray(points, dtype=np.float64) @ self.R.T + self.t
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (pc[:, :2] / z[:, None]) @ self.K[:2, :2].T + self.K[:2, 2]
        return uv, z


@dataclass(frozen=True)
class CameraArrays:
    """Every camera's numbers stacked for the numba kernels."""

    R: np.ndarray  # (C, 3, 3)
    t: np.ndarray  # (C, 3)
    intrinsics: np.ndarray  # (C, 5): fx, fy, cx, cy, skew
    size: np.ndarray  # (C, 2) int64: width, height
    centres: np.ndarray  # (C, 3)


def stack(cameras: list[PinholeCamera]) -> CameraArrays:
    return CameraArrays(
        R=np.ascontiguousarray([c.R for c in cameras], dtype=np.float64).reshape(-1, 3, 3),
        t=np.ascontiguousarray([c.t for c in cameras], dtype=np.float64).reshape(-1, 3),
        intrinsics=np.ascontiguousarray([[c.K[0, 0], c.K[1, 1], c.K[0, 2], c.K[1, 2], c.K[0, 1]] for c in cameras],
                                        dtype=np.float64).reshape(-1, 5),
        size=np.ascontiguousarray([[c.width, c.height] for c in cameras], dtype=np.int64).reshape(-1, 2),
        centres=np.ascontiguousarray([c.centre for c in cameras], dtype=np.float64).reshape(-1, 3),
    )


def pixel_footprint_mm(cameras: list[PinholeCamera], point: np.ndarray) -> float:
    """Median size (mm) of one pixel at ``point`` over the cameras in front of it."""
    sizes = []
    for cam in cameras:
        _, z = cam.project(np.asarray(point, dtype=np.float64)[None])
        if z[0] > 0:
            sizes.append(z[0] / cam.focal)
    if not sizes:
        raise ValueError("no camera has the point in front of it")
    return float(np.median(sizes))
