"""The dense workspace as every stage after import sees it (COLMAP's mvs::Workspace, in Python).

Layout (what COLMAP's own dense tools expect, plus workspace.json)::

    WORKSPACE/images/<image name>                     undistorted images
    WORKSPACE/sparse/                                 PINHOLE cameras, rigs, frames, images, points3D
    WORKSPACE/stereo/patch-match.cfg                  reference image, then its source images
    WORKSPACE/stereo/fusion.cfg                       images to fuse
    WORKSPACE/stereo/{depth,normal,confidence}_maps/<image name>.<kind>.bin   the matchers' maps
    WORKSPACE/workspace.json                          frames, cameras, roles, pairs (contract/workspace_meta.py)
"""
from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np

from ..contract.workspace_meta import WorkspaceMeta, read_workspace_meta
from ..errors import WorkspaceError
from . import config, images, maps
from .model_guard import check_model_files
from .view import View


def read_sparse_model(sparse: Path):
    """The COLMAP model in ``sparse`` (pycolmap.Reconstruction); a WorkspaceError naming the file if broken."""
    import pycolmap

    check_model_files(sparse)  # pycolmap trusts the counts: a wrong one loops past the file's end
    try:
        return pycolmap.Reconstruction(str(sparse))
    except Exception as e:  # pycolmap raises plain RuntimeError/ValueError for broken models
        raise WorkspaceError(f"cannot read the sparse model ({' '.join(str(e).split())})", file=sparse) from None


class DenseWorkspace:
    """One dense workspace. The sparse model and workspace.json are read once, when first needed."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"DenseWorkspace({str(self.path)!r})"

    # --- what the files say
    @cached_property
    def reconstruction(self):
        """The sparse model (pycolmap.Reconstruction)."""
        sparse = self.path / "sparse"
        if not sparse.is_dir():
            raise WorkspaceError("not a COLMAP dense workspace (no sparse/ model)", file=self.path)
        return read_sparse_model(sparse)

    @cached_property
    def meta(self) -> WorkspaceMeta:
        """workspace.json (raises WorkspaceError if the workspace has none: a plain COLMAP workspace)."""
        return read_workspace_meta(self.path)

    @property
    def has_meta(self) -> bool:
        return (self.path / "workspace.json").is_file()

    @cached_property
    def sources(self) -> dict[str, list[str]]:
        """patch-match.cfg: reference image -> its source images (every stereo image that has sources)."""
        return config.read_patch_match_cfg(self.path)

    @cached_property
    def stereo_images(self) -> list[str]:
        """fusion.cfg: the images whose depth maps are fused."""
        return config.read_fusion_cfg(self.path)

    # --- views
    @cached_property
    def _views(self) -> dict[str, View]:
        rec = self.reconstruction
        where = self.meta.image_index() if self.has_meta else {}
        out = {}
        for im in sorted(rec.images.values(), key=lambda im: im.image_id):
            cam = rec.cameras[im.camera_id]
            m = im.cam_from_world().matrix()
            frame, camera = where.get(im.name, ("", ""))
            out[im.name] = View(im.name, np.asarray(cam.calibration_matrix()), m[:, :3].copy(), m[:, 3].copy(),
                                cam.width, cam.height, camera, frame)
        return out

    def views(self, names: list[str] | None = None) -> list[View]:
        """Every view in COLMAP's image index order (sorted image id, as fused.ply.vis counts them), or
        those of ``names`` in that order."""
        if names is None:
            return list(self._views.values())
        wanted = set(names)
        missing = wanted - self._views.keys()
        if missing:
            raise WorkspaceError(f"image {sorted(missing)[0]!r} is not in the sparse model", file=self.path / "sparse")
        return [v for n, v in self._views.items() if n in wanted]

    def view(self, name: str) -> View:
        try:
            return self._views[name]
        except KeyError:
            raise WorkspaceError(f"image {name!r} is not in the sparse model", file=self.path / "sparse") from None

    def stereo_views(self) -> list[View]:
        """The views of fusion.cfg's images, in COLMAP's image index order."""
        return self.views(self.stereo_images)

    def centres(self) -> np.ndarray:
        """(I, 3) camera centre per image index (COLMAP's order)."""
        return np.array([v.centre for v in self.views()])

    def image_name(self, frame: str, camera: str) -> str:
        try:
            return self.meta.frames[frame][camera]
        except KeyError:
            raise WorkspaceError(f"frame {frame!r} has no image of camera {camera!r}",
                                 file=self.path / "workspace.json", field="frames") from None

    def depth_range(self, name: str) -> tuple[float, float] | None:
        """workspace.json's (near, far) in mm for image ``name``; None when it does not say."""
        return self.meta.depth_ranges.get(name) if self.has_meta else None

    def mask_path(self, name: str) -> Path | None:
        """The silhouette mask of image ``name`` (non-zero = subject) workspace.json names; None if none."""
        mask = self.meta.masks.get(name) if self.has_meta else None
        return self.path / mask if mask else None

    # --- pixels
    def image_path(self, name: str) -> Path:
        return self.path / "images" / name

    def load(self, name: str, max_image_size: int | None = None) -> View:
        """The view of ``name`` at its matching size with its grey image (see :mod:`.images`)."""
        return images.load_view(self.view(name), self.image_path(name), max_image_size)

    def matching_view(self, name: str, max_image_size: int | None) -> View:
        """The view of ``name`` at the size its maps have when matched with ``max_image_size`` (no pixels read)."""
        v = self.view(name)
        w, h = images.matching_size(v.width, v.height, max_image_size)
        return v if (w, h) == (v.width, v.height) else v.scaled(w, h)

    # --- maps
    def map_path(self, name: str, kind: str, what: str = "depth") -> Path:
        return maps.map_path(self.path, name, kind, what)

    def read_map(self, name: str, kind: str, what: str = "depth") -> np.ndarray:
        return maps.read_map(self.map_path(name, kind, what))

    def write_map(self, name: str, kind: str, array: np.ndarray, what: str = "depth") -> Path:
        return maps.write_map(self.map_path(name, kind, what), array)
