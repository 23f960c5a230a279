"""Score a workspace's depth maps against a ground-truth mesh, camera by camera."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..meshio import read_mesh
from ..workspace import DenseWorkspace
from .covisibility import covisible
from .metrics import DepthScores, score_depth
from .raster import rasterize


def workspace_ground_truth(workspace: str | Path, gt_mesh: str | Path, *,
                           max_image_size: int | None = None) -> dict[str, tuple]:
    """Per reference image: (camera as the matcher saw it at ``max_image_size``, ground-truth depth in
    COLMAP's dense convention)."""
    v, f = read_mesh(gt_mesh)
    ws = DenseWorkspace(workspace)
    out = {}
    for name in ws.sources:
        cam = ws.matching_view(name, max_image_size).calibrated()
        out[name] = (cam, rasterize(cam, v, f, pixel_offset=0.0)[0])
    return out


def score_workspace_depth_maps(workspace: str | Path, gt_mesh: str | Path, *, max_image_size: int | None = None,
                               kind: str = "geometric",
                               names: list[str] | None = None) -> dict[str, tuple[DepthScores, np.ndarray, np.ndarray]]:
    """{image: (scores, depth, ground truth)} over ground-truth pixels another stereo camera also sees.

    ``max_image_size``: the size the maps were computed at.
    """
    truth = workspace_ground_truth(workspace, gt_mesh, max_image_size=max_image_size)
    ws = DenseWorkspace(workspace)
    out = {}
    for name in names or list(truth):
        cam, gt = truth[name]
        mask = covisible(cam, gt, [truth[o] for o in truth if o != name])
        depth = ws.read_map(name, kind)
        out[name] = (score_depth(depth, gt, mask=mask), depth, np.where(mask, gt, 0.0))
    return out
