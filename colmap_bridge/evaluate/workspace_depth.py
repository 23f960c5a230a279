"""Score a workspace's depth maps against a ground-truth mesh, camera by camera."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..calibration.camera import CalibratedCamera
from ..colmap_model.maps import map_path, read_map
from ..meshio import read_mesh
from .covisibility import covisible
from .metrics import DepthScores, score_depth
from .raster import rasterize


def workspace_ground_truth(workspace: str | Path, gt_mesh: str | Path, options=None) -> dict[str, tuple]:
    """Per reference image: (camera as the matcher saw it, ground-truth depth in COLMAP's dense convention)."""
    from ..mvs.patchmatch import CpuPatchMatch, PatchMatchOptions

    v, f = read_mesh(gt_mesh)
    pm = CpuPatchMatch(workspace, options or PatchMatchOptions())
    out = {}
    for name in pm.config:
        view = pm.view(name)
        h, w = view.image.shape
        cam = CalibratedCamera(name=name, width=w, height=h, fx=view.K[0, 0], fy=view.K[1, 1], cx=view.K[0, 2],
                               cy=view.K[1, 2], rotation=view.R, translation=view.t)
        out[name] = (cam, rasterize(cam, v, f, pixel_offset=0.0)[0])
    return out


def score_workspace_depth_maps(workspace: str | Path, gt_mesh: str | Path, *, options=None, kind: str = "geometric",
                               names: list[str] | None = None) -> dict[str, tuple[DepthScores, np.ndarray, np.ndarray]]:
    """{image: (scores, depth, ground truth)} over ground-truth pixels another stereo camera also sees.

    ``options`` (PatchMatchOptions) give the image size the maps were computed at.
    """
    truth = workspace_ground_truth(workspace, gt_mesh, options)
    out = {}
    for name in names or list(truth):
        cam, gt = truth[name]
        mask = covisible(cam, gt, [truth[o] for o in truth if o != name])
        depth = read_map(map_path(workspace, name, kind))
        out[name] = (score_depth(depth, gt, mask=mask), depth, np.where(mask, gt, 0.0))
    return out
