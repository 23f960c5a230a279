"""Pinhole cameras of an undistorted COLMAP workspace, as plain numpy.

Pixel convention (COLMAP's): x right, y down, z forward; the centre of the top-left pixel is
(0.5, 0.5), so the pixel holding image point (u, v) is (floor(v), floor(u)).
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import TexturingError

# "frame_000/TEXTURE_1C_000.png": role prefix, camera name, frame number.
IMAGE_NAME = re.compile(r"^(?:.*/)?(?P<role>[A-Za-z]+)_(?P<camera>.+)_(?P<frame>\d+)\.[A-Za-z0-9]+$")
WORKSPACE_FILE = "workspace.json"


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


def parse_image_name(name: str) -> tuple[str, str, str]:
    """"frame_000/TEXTURE_1C_000.png" -> ("TEXTURE", "1C", "000")."""
    m = IMAGE_NAME.match(name)
    if m is None:
        raise TexturingError(f"image name {name!r} is not ROLE_CAMERA_FRAME.ext", field="image name")
    return m["role"], m["camera"], m["frame"]


def workspace_roles(workspace: str | Path) -> dict[str, str]:
    """Camera name -> role from the workspace's workspace.json (empty if the file is absent)."""
    path = Path(workspace) / WORKSPACE_FILE
    if not path.is_file():
        return {}
    try:
        roles = json.loads(path.read_text(encoding="utf-8")).get("roles", {})
    except (OSError, ValueError) as e:
        raise TexturingError(f"not readable JSON ({e})", file=path) from None
    if not isinstance(roles, dict):
        raise TexturingError("expected an object camera -> role", file=path, field="roles")
    return {str(k): str(v) for k, v in roles.items()}


def load_cameras(workspace: str | Path, *, role: str | None = "texture", roles: dict[str, str] | None = None,
                 frame: str | None = None) -> list[PinholeCamera]:
    """The PINHOLE cameras of an undistorted workspace (``workspace/sparse``, images in ``workspace/images``).

    ``roles`` (camera -> role, e.g. from the manifest) defaults to workspace.json's, falling back
    to the image name's prefix; only cameras whose role equals ``role`` are returned (all if
    None), for one ``frame`` ("000") or all frames, sorted by camera name.
    """
    import pycolmap

    workspace = Path(workspace)
    sparse = workspace / "sparse"
    if not (sparse / "cameras.bin").is_file() and not (sparse / "cameras.txt").is_file():
        raise TexturingError("no COLMAP model (cameras.bin) in the workspace's sparse/ folder", file=sparse)
    try:
        rec = pycolmap.Reconstruction(str(sparse))
    except Exception as e:  # pycolmap raises plain RuntimeError/ValueError on bad models
        raise TexturingError(f"not a readable COLMAP model ({e})", file=sparse) from None
    roles = roles if roles is not None else workspace_roles(workspace)
    cameras = []
    for image in rec.images.values():
        prefix, name, image_frame = parse_image_name(image.name)
        if frame is not None and image_frame != frame:
            continue
        if role is not None and roles.get(name, prefix.lower()) != role:
            continue
        cam = rec.cameras[image.camera_id]
        if cam.model.name not in ("PINHOLE", "SIMPLE_PINHOLE"):
            raise TexturingError(f"camera {image.camera_id} of {image.name} is {cam.model.name}, expected PINHOLE "
                                 "(use the undistorted dense workspace)", file=sparse, field="model")
        m = np.asarray(image.cam_from_world().matrix(), dtype=np.float64)
        cameras.append(PinholeCamera(name=name, K=np.asarray(cam.calibration_matrix(), dtype=np.float64),
                                     R=m[:, :3].copy(), t=m[:, 3].copy(), width=int(cam.width),
                                     height=int(cam.height), image_path=workspace / "images" / image.name))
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
