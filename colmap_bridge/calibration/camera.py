"""The one camera model every reader produces.

Pixels follow COLMAP's convention: the centre of the top-left pixel is (0.5, 0.5).
Lengths are millimetres. ``rotation``/``translation`` are cam_from_world
(``x_cam = R x_world + t``), camera axes x right, y down, z forward.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .distortion import Distortion, NoDistortion


@dataclass(frozen=True, kw_only=True)
class CalibratedCamera:
    name: str
    width: int  # pixels; 0 while unknown (Tsai files do not store the image height)
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    rotation: np.ndarray = field(repr=False)  # (3, 3) cam_from_world
    translation: np.ndarray = field(repr=False)  # (3,) mm
    distortion: Distortion = NoDistortion()
    source: Path | None = None
    image_name: str | None = None  # set by formats that name the image (Middlebury)

    def replace(self, **changes) -> "CalibratedCamera":
        return dataclasses.replace(self, **changes)

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates, (3,) mm."""
        return -self.rotation.T @ self.translation

    @property
    def viewing_direction(self) -> np.ndarray:
        """Optical axis (camera +z) in world coordinates, unit (3,)."""
        return self.rotation[2].copy()

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def cam_from_world(self) -> np.ndarray:
        """(3, 4) matrix [R | t]."""
        return np.hstack([self.rotation, self.translation[:, None]])

    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world mm -> (N, 3) camera mm."""
        return np.asarray(points, dtype=np.float64) @ self.rotation.T + self.translation

    def pixels_to_normalized(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) distorted pixels -> (N, 2) undistorted normalized coordinates."""
        uv = np.asarray(uv, dtype=np.float64)
        xd = np.stack([(uv[..., 0] - self.cx) / self.fx, (uv[..., 1] - self.cy) / self.fy], axis=-1)
        return self.distortion.undistort(xd)

    def normalized_to_pixels(self, xu: np.ndarray) -> np.ndarray:
        """(N, 2) undistorted normalized -> (N, 2) distorted pixels."""
        xd = self.distortion.distort(xu)
        return np.stack([xd[..., 0] * self.fx + self.cx, xd[..., 1] * self.fy + self.cy], axis=-1)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) world mm -> ((N, 2) pixels, (N,) depth along z in mm)."""
        pc = self.world_to_camera(points)
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xu = pc[:, :2] / z[:, None]
        return self.normalized_to_pixels(xu), z

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        u, v = uv[..., 0], uv[..., 1]
        return (u >= margin) & (v >= margin) & (u <= self.width - margin) & (v <= self.height - margin)
