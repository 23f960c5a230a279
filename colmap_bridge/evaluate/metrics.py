"""Scores against ground truth: DTU, Middlebury and ETH3D-style surface figures, depth-map errors."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from .distance import MeshDistance, sample_surface
from .nearest import NearestPoints

DTU_MAX_DISTANCE_MM = 20.0
MIDDLEBURY_ACCURACY_SHARE = 0.9
MIDDLEBURY_COMPLETENESS_MM = 1.25


@dataclass(frozen=True)
class SurfaceScores:
    accuracy_mm: float  # DTU: mean distance reconstruction -> ground truth (distances >= 20 mm ignored)
    completeness_mm: float  # DTU: mean distance ground truth -> reconstruction (same cut)
    overall_mm: float
    accuracy90_mm: float  # Middlebury: 90 % of the reconstruction lies within this of the ground truth
    completeness_pct: float  # Middlebury: % of ground truth within 1.25 mm of the reconstruction
    tolerance_mm: float
    precision_pct: float  # ETH3D: % of reconstruction within tolerance of the ground truth
    recall_pct: float  # ETH3D: % of ground truth within tolerance of the reconstruction
    f1_pct: float
    points: int
    gt_samples: int

    def to_dict(self) -> dict:
        return asdict(self)

    def format_text(self) -> str:
        return "\n".join([
            f"accuracy      {self.accuracy_mm:8.4f} mm   (DTU mean, reconstruction -> truth)",
            f"completeness  {self.completeness_mm:8.4f} mm   (DTU mean, truth -> reconstruction)",
            f"overall       {self.overall_mm:8.4f} mm",
            f"accuracy 90%  {self.accuracy90_mm:8.4f} mm   (Middlebury)",
            f"complete      {self.completeness_pct:8.2f} %    within {MIDDLEBURY_COMPLETENESS_MM} mm (Middlebury)",
            f"precision     {self.precision_pct:8.2f} %    within {self.tolerance_mm} mm",
            f"recall        {self.recall_pct:8.2f} %    within {self.tolerance_mm} mm",
            f"F1            {self.f1_pct:8.2f} %",
            f"({self.points} points against {self.gt_samples} ground-truth samples)",
        ])


def _mean_below(d: np.ndarray, limit: float) -> float:
    d = d[d < limit]
    return float(d.mean()) if len(d) else float("nan")


def score_points(points: np.ndarray, gt_vertices: np.ndarray, gt_faces: np.ndarray, *, tolerance_mm: float = 0.5,
                 gt_visible_faces: np.ndarray | None = None, sample_spacing_mm: float | None = None, seed: int = 0,
                 return_distances: bool = False, distance: MeshDistance | None = None):
    """Score a point cloud (N, 3 mm) against a ground-truth mesh.

    Only ground truth the cameras could see counts: ``gt_visible_faces`` (bool per face)
    restricts the ground-truth side (completeness, recall); reconstruction points are
    measured to the whole mesh (exact point-to-surface distances). Ground truth is sampled
    every ``sample_spacing_mm`` (default tolerance / 5). With ``return_distances`` also
    returns the per-point distances (for heat maps). ``distance``: the ground truth's MeshDistance when
    the caller scores several clouds against it (built here otherwise).
    """
    points = np.asarray(points, dtype=np.float64)
    faces = np.asarray(gt_faces)
    if len(points) == 0:
        raise ValueError("no points to score")
    to_gt = (distance or MeshDistance(gt_vertices, faces)).query(points)
    seen = faces if gt_visible_faces is None else faces[np.asarray(gt_visible_faces, bool)]
    gt_samples, _ = sample_surface(gt_vertices, seen, sample_spacing_mm or tolerance_mm / 5, seed=seed)
    to_rec, _ = NearestPoints(points).query(gt_samples)
    acc, comp = _mean_below(to_gt, DTU_MAX_DISTANCE_MM), _mean_below(to_rec, DTU_MAX_DISTANCE_MM)
    precision = 100 * float(np.mean(to_gt <= tolerance_mm))
    recall = 100 * float(np.mean(to_rec <= tolerance_mm))
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    scores = SurfaceScores(accuracy_mm=acc, completeness_mm=comp, overall_mm=(acc + comp) / 2,
                           accuracy90_mm=float(np.quantile(to_gt, MIDDLEBURY_ACCURACY_SHARE)),
                           completeness_pct=100 * float(np.mean(to_rec <= MIDDLEBURY_COMPLETENESS_MM)),
                           tolerance_mm=tolerance_mm, precision_pct=precision, recall_pct=recall, f1_pct=f1,
                           points=len(points), gt_samples=len(gt_samples))
    return (scores, to_gt) if return_distances else scores


def score_mesh(vertices: np.ndarray, faces: np.ndarray, gt_vertices: np.ndarray, gt_faces: np.ndarray, *,
               tolerance_mm: float = 0.5, **kwargs):
    """Score a mesh by sampling it as densely as the ground truth (tolerance / 5)."""
    pts, _ = sample_surface(vertices, faces, kwargs.get("sample_spacing_mm") or tolerance_mm / 5, seed=1)
    return score_points(pts, gt_vertices, gt_faces, tolerance_mm=tolerance_mm, **kwargs)


@dataclass(frozen=True)
class DepthScores:
    median_abs_mm: float
    mean_abs_mm: float
    valid_within_pct: float  # % of ground-truth pixels with an estimate within tolerance
    outliers_pct: float  # % of estimated pixels (where ground truth exists) off by more than outlier_mm
    tolerance_mm: float
    outlier_mm: float
    gt_pixels: int

    def to_dict(self) -> dict:
        return asdict(self)

    def format_text(self) -> str:
        return "\n".join([
            f"median |error|  {self.median_abs_mm:8.4f} mm",
            f"mean |error|    {self.mean_abs_mm:8.4f} mm",
            f"valid within    {self.valid_within_pct:8.2f} %  of {self.gt_pixels} ground-truth pixels, tolerance {self.tolerance_mm} mm",
            f"outliers        {self.outliers_pct:8.2f} %  of estimates off by more than {self.outlier_mm} mm",
        ])


def score_depth(depth: np.ndarray, gt: np.ndarray, *, mask: np.ndarray | None = None, tolerance_mm: float = 1.0,
                outlier_mm: float = 2.0) -> DepthScores:
    """Depth map (H, W mm, <= 0 invalid) against ground truth; ``mask`` limits which GT pixels count."""
    depth, gt = np.asarray(depth, np.float64), np.asarray(gt, np.float64)
    if depth.shape != gt.shape:
        raise ValueError(f"{depth.shape=} but ground truth is {gt.shape}")
    has_gt = gt > 0 if mask is None else (gt > 0) & np.asarray(mask, bool)
    est = has_gt & (depth > 0)
    err = np.abs(depth[est] - gt[est])
    n = int(has_gt.sum())
    return DepthScores(median_abs_mm=float(np.median(err)) if len(err) else float("nan"),
                       mean_abs_mm=float(err.mean()) if len(err) else float("nan"),
                       valid_within_pct=100 * float((err <= tolerance_mm).sum() / max(n, 1)),
                       outliers_pct=100 * float((err > outlier_mm).mean()) if len(err) else 0.0,
                       tolerance_mm=tolerance_mm, outlier_mm=outlier_mm, gt_pixels=n)
