"""The workspace's cameras as plain arrays, in COLMAP's image index order (sorted image id)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class View:
    """A pinhole view of the dense workspace (world -> camera: R x + t), image ``name``."""

    name: str
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int

    @property
    def centre(self) -> np.ndarray:
        return -self.R.T @ self.t

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) pixel positions in the dense maps' convention (ray through integer pixels), (N,) depth."""
        cam = points @ self.R.T + self.t
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = cam[:, :2] / z[:, None] * np.diag(self.K)[:2] + self.K[:2, 2]
        return uv, z

    def calibrated(self):
        """As a distortion-free :class:`~colmap_bridge.calibration.camera.CalibratedCamera` (for the rasterizer)."""
        from ..calibration.camera import CalibratedCamera

        return CalibratedCamera(name=self.name, width=self.width, height=self.height, fx=self.K[0, 0], fy=self.K[1, 1],
                                cx=self.K[0, 2], cy=self.K[1, 2], rotation=self.R, translation=self.t)

    def scaled(self, width: int, height: int) -> "View":
        """The same view at another image size (as the matchers' ``max_image_size`` makes it)."""
        K = self.K.copy()
        K[0] *= width / self.width
        K[1] *= height / self.height
        return View(self.name, K, self.R, self.t, width, height)


def workspace_views(workspace: str | Path) -> list[View]:
    import pycolmap

    rec = pycolmap.Reconstruction(str(Path(workspace) / "sparse"))
    views = []
    for im in sorted(rec.images.values(), key=lambda im: im.image_id):
        cam = rec.cameras[im.camera_id]
        m = im.cam_from_world().matrix()
        views.append(View(im.name, np.asarray(cam.calibration_matrix()), m[:, :3].copy(), m[:, 3].copy(),
                          cam.width, cam.height))
    return views
