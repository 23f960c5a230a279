"""Where the surface is lost, stage by stage.

With ground truth: the completeness (share of the true surface within a tolerance of what a
stage produced) of each matcher's depth maps, of all matchers together, of the fused cloud
before and after cleanup, and of the mesh. Between two stages of the chain matchers -> fusion ->
cleanup -> mesh, ``lost_pct`` is the true surface the earlier stage had and the later one does
not, ``gained_pct`` the reverse (meshing fills small holes). The same figures are split by how
many stereo cameras see the true surface: 2 is mostly surface only one pair sees (the sides of
the head, under the brow), 3 and more is seen by both pairs.

Without ground truth: per stereo image, the share of its foreground (the subject against the
rig's dark backdrop) that each matcher matched and that the mesh covers.
"""
from __future__ import annotations

import numpy as np
from ..evaluate.distance import sample_surface
from ..evaluate.within import SamplesWithin
from ..volume.silhouettes import SilhouetteOptions, threshold_silhouette
from ..workspace import View

CHAIN = ("matchers", "fusion", "cleanup", "mesh")
# the subject's own pixels: no dilation (that is for carving, where too large is safe)
FOREGROUND = SilhouetteOptions(dilate_px=0, erode_px=0, fill_holes=True)


def map_points(view: View, depth: np.ndarray) -> np.ndarray:
    """World points (N, 3) of a dense depth map (pixel (col, row) is the ray K^-1 (col, row, 1))."""
    rows, cols = np.nonzero(depth > 0)
    rays = np.stack([cols, rows, np.ones_like(cols)], axis=1).astype(np.float64) @ np.linalg.inv(view.K).T
    return (rays * depth[rows, cols, None].astype(np.float64) - view.t) @ view.R


def truth_waterfall(stage_points: dict[str, np.ndarray], gt_vertices: np.ndarray, gt_faces: np.ndarray, *,
                    stereo_views: np.ndarray | None = None, min_stereo_views: int = 2, tolerance_mm: float = 1.0,
                    sample_spacing_mm: float | None = None) -> dict:
    """``stage_points``: {stage: (N, 3) points or a list of such arrays}, stages named ``matcher <name>``
    and those of CHAIN; ``"matchers": None`` is the union of the ``matcher`` stages.

    Ground truth counts where ``stereo_views`` (per face) >= ``min_stereo_views`` (all of it without
    ``stereo_views``); it is sampled every ``sample_spacing_mm`` (default tolerance / 2: completeness
    is a mean over the samples, which their density does not bias, and the report stays quick).
    """
    faces = np.asarray(gt_faces)
    views = np.full(len(faces), min_stereo_views) if stereo_views is None else np.asarray(stereo_views)
    keep = views >= min_stereo_views
    samples, tri = sample_surface(gt_vertices, faces[keep], sample_spacing_mm or tolerance_mm / 2, seed=0)
    sample_views = views[keep][tri]
    groups = {"all": np.ones(len(samples), bool)}
    for k in np.unique(sample_views):
        groups[f"seen_by_{k}_stereo_cameras"] = sample_views == k
    # one grid over the samples for every stage (the samples are few, the stages' points many)
    within = SamplesWithin(samples, tolerance_mm)
    covered = {}
    for name, p in stage_points.items():
        if p is None and name == "matchers":
            covered[name] = np.any([c for n, c in covered.items() if n.startswith("matcher ")], axis=0)
        else:
            covered[name] = within.covered(p)  # a list of arrays: their union
    out: dict = {"tolerance_mm": tolerance_mm, "gt_samples": int(len(samples)), "stages": {}}
    previous = None
    for name, cov in covered.items():
        row = {group: 100 * float(cov[sel].mean()) if sel.any() else 0.0 for group, sel in groups.items()}
        if name in CHAIN and previous is not None:
            row["lost_pct"] = 100 * float((covered[previous] & ~cov).mean())
            row["gained_pct"] = 100 * float((cov & ~covered[previous]).mean())
            row["lost_by_group_pct"] = {g: 100 * float((covered[previous] & ~cov)[sel].mean())
                                        for g, sel in groups.items() if g != "all" and sel.any()}
        if name in CHAIN:
            previous = name
        out["stages"][name] = row
    out["completeness_pct"] = {name: row["all"] for name, row in out["stages"].items()}
    return out


def foreground(grey: np.ndarray) -> np.ndarray:
    """(H, W) bool: the subject's pixels in a stereo image (bright against the dark backdrop)."""
    return threshold_silhouette(grey, FOREGROUND)


def foreground_shares(fg: np.ndarray, matched: dict[str, np.ndarray], meshed: np.ndarray) -> dict:
    """Shares (%) of an image's foreground that each matcher matched, that any did, that the mesh covers."""
    n = max(int(fg.sum()), 1)
    union = np.zeros_like(fg)
    out = {"foreground_pct_of_image": 100 * float(fg.mean())}
    for name, m in matched.items():
        out[f"{name}_pct_of_foreground"] = 100 * float((m & fg).sum() / n)
        union |= m
    out["matched_pct_of_foreground"] = 100 * float((union & fg).sum() / n)
    out["meshed_pct_of_foreground"] = 100 * float((meshed & fg).sum() / n)
    out["meshed_and_matched_pct_of_foreground"] = 100 * float((meshed & union & fg).sum() / n)
    return out
