"""The vertical pairs of a workspace, frame by frame, as undistorted views."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ...errors import WorkspaceError
from .rectify import View


@dataclass
class PairJob:
    frame: str
    ref: str  # camera names
    tgt: str

    @property
    def label(self) -> str:
        return f"{self.ref}_{self.tgt}" if self.frame is None else f"{self.frame}/{self.ref}_{self.tgt}"


class WorkspaceViews:
    """Reads the sparse model once and serves views by (frame, camera)."""

    def __init__(self, workspace: str | Path, max_image_size: int = -1):
        import pycolmap

        self.workspace = Path(workspace)
        self.max_image_size = max_image_size
        meta_path = self.workspace / "workspace.json"
        try:
            self.meta = json.loads(meta_path.read_text())
        except (OSError, ValueError) as e:
            raise WorkspaceError(f"not a colmap-bridge workspace ({e})", file=meta_path) from None
        for key in ("frames", "pairs"):
            if key not in self.meta:
                raise WorkspaceError("missing", file=meta_path, field=key)
        try:
            self.rec = pycolmap.Reconstruction(str(self.workspace / "sparse"))
        except Exception as e:  # pycolmap raises plain RuntimeError/ValueError for broken models
            raise WorkspaceError(f"cannot read the sparse model ({e})", file=self.workspace / "sparse") from None
        self._by_name = {im.name: im for im in self.rec.images.values()}
        self._cache: dict[tuple[str, str], View] = {}

    def jobs(self) -> list[PairJob]:
        return [PairJob(frame, a, b) for frame, images in sorted(self.meta["frames"].items())
                for a, b in self.meta["pairs"] if a in images and b in images]

    def image_name(self, frame: str, camera: str) -> str:
        return self.meta["frames"][frame][camera]

    def frame_cameras(self, frame: str) -> list[str]:
        return list(self.meta["frames"][frame])

    def view(self, frame: str, camera: str) -> View:
        key = (frame, camera)
        if key not in self._cache:
            name = self.image_name(frame, camera)
            image = self._by_name.get(name)
            if image is None:
                raise WorkspaceError(f"image {name!r} of workspace.json is not in the sparse model", file=self.workspace / "sparse")
            path = self.workspace / "images" / name
            grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            if grey is None:
                raise WorkspaceError("cannot read the undistorted image", file=path)
            cam = self.rec.cameras[image.camera_id]
            fx, fy, cx, cy = cam.params[:4]
            K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
            if 0 < self.max_image_size < max(grey.shape):
                # as PatchMatch scales (so both matchers' maps share a size): K by the actual
                # rounded size ratio per axis
                h0, w0 = grey.shape
                scale = self.max_image_size / max(grey.shape)
                grey = cv2.resize(grey, (round(w0 * scale), round(h0 * scale)), interpolation=cv2.INTER_AREA)
                K[0] *= grey.shape[1] / w0
                K[1] *= grey.shape[0] / h0
            m = image.cam_from_world().matrix()
            self._cache[key] = View(name, camera, grey.astype(np.float32), K, m[:, :3].copy(), m[:, 3].copy())
        return self._cache[key]
