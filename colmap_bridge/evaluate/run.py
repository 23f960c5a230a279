"""File-level scoring behind ``colmap-bridge evaluate``: inputs on disk -> scores, JSON, heat map."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import atomic
from ..errors import BridgeError
from ..meshio import read_ply
from ..validation import at_least, check_fields, positive
from .heatmap import cloud_heatmap, depth_heatmap
from .metrics import score_depth, score_points
from .distance import sample_surface, surface_order

# ground truth counts where at least this many stereo cameras see it (face property stereo_views)
MIN_STEREO_VIEWS = 2


@dataclass(frozen=True, kw_only=True)
class EvaluateOptions:
    tolerance_mm: float | None = None  # default 0.5 for surfaces, 1.0 for depth maps
    outlier_mm: float = 2.0
    min_stereo_views: int = MIN_STEREO_VIEWS  # 0 = all ground truth counts
    heatmap_max_mm: float = 1.0

    def validate(self) -> "EvaluateOptions":
        check_fields(self)
        positive(self, "tolerance_mm", "outlier_mm", "heatmap_max_mm")
        at_least(self, 0, "min_stereo_views")
        return self


def load_depth(path: str | Path) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise BridgeError("file does not exist", file=path)
    if path.suffix.lower() == ".exr":
        from ..exr import read_exr

        return read_exr(path)
    if path.suffix.lower() == ".bin":
        from ..workspace.maps import read_map

        d = read_map(path)
        if d.ndim != 2:
            raise BridgeError(f"expected a one-channel depth map, got {d.shape[2]} channels", file=path)
        return d
    if path.suffix.lower() == ".npy":
        return np.load(path)
    raise BridgeError("expected a depth map (.exr, COLMAP .bin or .npy)", file=path)


def load_mask(path: str | Path) -> np.ndarray:
    import cv2

    m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise BridgeError("not a readable mask image", file=path)
    return m > 0


def _ply(path: Path) -> dict:
    if not path.is_file():
        raise BridgeError("file does not exist", file=path)
    return read_ply(path)


def evaluate_surface(recon: str | Path, gt_mesh: str | Path, options: EvaluateOptions = EvaluateOptions()):
    """Score a point cloud or mesh (.ply) against the ground-truth mesh. Returns (scores, points, distances)."""
    recon, gt_mesh = Path(recon), Path(gt_mesh)
    tol = options.tolerance_mm or 0.5
    gt = _ply(gt_mesh)
    if "face" not in gt:
        raise BridgeError("ground truth must be a mesh (no faces)", file=gt_mesh, field="face")
    gv = np.stack([gt["vertex"][k] for k in "xyz"], axis=1).astype(np.float64)
    gf = gt["face"]["vertex_indices"].astype(np.int64)
    visible = None
    if options.min_stereo_views > 0:
        if "stereo_views" not in gt["face"]:
            raise BridgeError("has no face property 'stereo_views'; pass min_stereo_views=0 to count all ground truth",
                              file=gt_mesh, field="stereo_views")
        visible = gt["face"]["stereo_views"] >= options.min_stereo_views
    rec = _ply(recon)
    pts = np.stack([rec["vertex"][k] for k in "xyz"], axis=1).astype(np.float64)
    order = None
    if "face" in rec and len(rec["face"]["vertex_indices"]):
        rec_faces = rec["face"]["vertex_indices"].astype(np.int64)
        vertices = pts
        pts, on = sample_surface(vertices, rec_faces, tol / 5, seed=1)
        order = surface_order(vertices, rec_faces, on)
    if len(pts) == 0:
        raise BridgeError("has no points", file=recon, field="vertex")
    scores, dist = score_points(pts, gv, gf, tolerance_mm=tol, gt_visible_faces=visible, return_distances=True,
                                points_order=order)
    return scores, pts, dist


def evaluate(recon: str | Path, *, gt_mesh: str | Path | None = None, gt_depth: str | Path | None = None,
             mask: str | Path | None = None, options: EvaluateOptions = EvaluateOptions(),
             json_path: str | Path | None = None, heatmap_path: str | Path | None = None):
    """Score ``recon`` (a .ply against ``gt_mesh``, or a depth map against ``gt_depth``); write JSON/heat map."""
    options.validate()
    recon = Path(recon)
    if (gt_mesh is None) == (gt_depth is None):
        raise BridgeError("give exactly one of a ground-truth mesh or a ground-truth depth map", file=recon)
    if gt_mesh is not None:
        scores, pts, dist = evaluate_surface(recon, gt_mesh, options)
        if heatmap_path:
            cloud_heatmap(heatmap_path, pts, dist, options.heatmap_max_mm)
        kind = "surface"
    else:
        depth, gt = load_depth(recon), load_depth(gt_depth)
        if depth.shape != gt.shape:
            raise BridgeError(f"depth map is {depth.shape[1]}x{depth.shape[0]} but the ground truth {gt_depth} is "
                              f"{gt.shape[1]}x{gt.shape[0]}", file=recon, field="size")
        m = load_mask(mask) if mask else None
        scores = score_depth(depth, gt, mask=m, tolerance_mm=options.tolerance_mm or 1.0, outlier_mm=options.outlier_mm)
        if heatmap_path:
            depth_heatmap(heatmap_path, depth, np.where(m, gt, 0) if m is not None else gt, options.heatmap_max_mm)
        kind = "depth"
    if json_path:
        atomic.write_text(json_path, json.dumps({"kind": kind, "input": str(recon), **scores.to_dict()}, indent=2) + "\n")
    return scores
