"""Pinhole cameras of an undistorted COLMAP workspace, as plain numpy.

Pixel convention (COLMAP's): x right, y down, z forward; the centre of the top-left pixel is
(0.5, 0.5), so the pixel holding image point (u, v) is (floor(v), floor(u)).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import TexturingError
from ..io.colmap_model import read_views
from ..io.workspace import read_workspace_info


@dataclass(frozen=True, kw_only=True)
class PinholeCamera:
    """K (3,3), R (3,3) and t (3,) with x_cam = R x_world + t; width, height in pixels."""

    name: str
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int
    image_path: Path | None = None

    @property
    def centre(self) -> np.ndarray:
        """(3,) camera centre in world coordinates."""
        return -self.R.T @ self.t

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """(n,3) world points -> (n,3) camera coordinates (same dtype as ``points``)."""
        R = self.R.astype(points.dtype, copy=False)
        return points @ R.T + self.t.astype(points.dtype, copy=False)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n,3) world points -> ((n,2) image points in pixels, (n,) depth z along the optical axis)."""
        cam = self.to_camera(points)
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / z
        uv = np.empty((len(cam), 2), cam.dtype)
        uv[:, 0] = self.K[0, 0] * cam[:, 0] * inv + self.K[0, 1] * cam[:, 1] * inv + self.K[0, 2]
        uv[:, 1] = self.K[1, 1] * cam[:, 1] * inv + self.K[1, 2]
        return uv, z

    def to_dict(self) -> dict:
        """JSON-ready calibration (for the deliverable's metadata)."""
        return {"name": self.name, "width": self.width, "height": self.height, "K": self.K.tolist(),
                "R_cam_from_world": self.R.tolist(), "t_cam_from_world": self.t.tolist(),
                "centre_world": self.centre.tolist(),
                "image": str(self.image_path) if self.image_path is not None else None}


def load_cameras(workspace: str | Path, *, role: str | None = "texture", roles: dict[str, str] | None = None,
                 frame: str | None = None) -> list[PinholeCamera]:
    """The PINHOLE cameras of an undistorted workspace (``workspace/sparse``, images in ``workspace/images``).

    Cameras, frames and roles are the import's (:func:`..io.colmap_model.read_views`: workspace.json,
    else the image names); ``roles`` (camera -> role, e.g. the manifest's) overrides the roles.
    Only cameras whose role equals ``role`` are returned (all if None), for one ``frame`` ("000")
    or all frames, sorted by camera name. Raises ReconstructionError for an unreadable model,
    TexturingError for a distorted one.
    """
    workspace = Path(workspace)
    sparse = workspace / "sparse"
    model = read_views(sparse, workspace / "images", read_workspace_info(workspace))
    cameras = []
    for view in model.views:
        if frame is not None and view.frame != frame:
            continue
        if role is not None and (roles.get(view.camera_name, view.role) if roles is not None else view.role) != role:
            continue
        if not view.is_pinhole:
            raise TexturingError(f"camera {view.camera_id} of {view.image_name} is {view.model}, expected PINHOLE "
                                 "(use the undistorted dense workspace)", file=sparse, field="model")
        K = np.array([[view.fx, 0.0, view.cx], [0.0, view.fy, view.cy], [0.0, 0.0, 1.0]])
        cameras.append(PinholeCamera(name=view.camera_name, K=K, R=np.ascontiguousarray(view.rotation),
                                     t=np.ascontiguousarray(view.translation),
                                     width=view.width, height=view.height, image_path=view.image_path))
    return sorted(cameras, key=lambda c: (c.name, str(c.image_path)))


def read_photo(camera: PinholeCamera, path: str | Path | None = None) -> np.ndarray:
    """The camera's image as (H, W, 3) uint8 (sRGB as stored), read with pycolmap; size checked."""
    import pycolmap

    path = Path(path if path is not None else camera.image_path)
    if not path.is_file():
        raise TexturingError("image file not found", file=path)
    bitmap = pycolmap.Bitmap.read(str(path), True)
    if bitmap is None:
        raise TexturingError("not a readable image", file=path)
    pixels = np.asarray(bitmap.to_array())
    if pixels.ndim == 2:
        pixels = np.repeat(pixels[..., None], 3, axis=2)
    if pixels.shape[:2] != (camera.height, camera.width):
        raise TexturingError(f"image is {pixels.shape[1]}x{pixels.shape[0]}, the camera model says "
                             f"{camera.width}x{camera.height}", file=path, field="size")
    return np.ascontiguousarray(pixels[..., :3])
