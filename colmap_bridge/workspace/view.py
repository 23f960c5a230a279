"""A posed pinhole view of the dense workspace, in the dense maps' pixel convention."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True, eq=False)
class View:
    """Image ``name`` of the workspace: world -> camera is ``R x + t`` (mm), ``K`` its PINHOLE intrinsics.

    ``K`` is COLMAP's: the top-left pixel's centre is (0.5, 0.5). Dense maps index rays by integer
    pixel, K^-1 (col, row, 1) (see :mod:`colmap_bridge.workspace.images` for what that means for
    the pixels). ``camera`` and ``frame`` come from workspace.json ("" for a plain COLMAP workspace).
    ``image`` holds the grey pixels (float32, 0..255) once loaded with
    :meth:`~colmap_bridge.workspace.DenseWorkspace.load`, at this view's size.
    """

    name: str
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int
    camera: str = ""
    frame: str = ""
    image: np.ndarray | None = None

    @property
    def centre(self) -> np.ndarray:
        return -self.R.T @ self.t

    @property
    def K_index(self) -> np.ndarray:
        """Intrinsics for array indices (OpenCV's convention: pixel (col, row) is at position (col, row))."""
        K = self.K.copy()
        K[:2, 2] -= 0.5
        return K

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) pixel positions in the dense maps' convention (ray through integer pixels), (N,) depth."""
        cam = points @ self.R.T + self.t
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = cam[:, :2] / z[:, None] * np.diag(self.K)[:2] + self.K[:2, 2]
        return uv, z

    def scaled(self, width: int, height: int) -> "View":
        """The same view at another image size: K scaled per axis by the sizes' actual ratios (rounding
        makes them differ per axis and per camera; one shared factor would shift rows by up to a
        quarter pixel). Without its image, which belongs to the old size."""
        K = self.K.copy()
        K[0] *= width / self.width
        K[1] *= height / self.height
        return replace(self, K=K, width=width, height=height, image=None)

    def calibrated(self):
        """As a distortion-free :class:`~colmap_bridge.calibration.camera.CalibratedCamera` (for the rasterizer)."""
        from ..calibration.camera import CalibratedCamera

        return CalibratedCamera(name=self.name, width=self.width, height=self.height, fx=self.K[0, 0], fy=self.K[1, 1],
                                cx=self.K[0, 2], cy=self.K[1, 2], rotation=self.R, translation=self.t)
