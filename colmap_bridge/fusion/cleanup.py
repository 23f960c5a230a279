"""Fused cloud cleanup (seed step 13): statistical outliers, optional voxel grid, normals.

Each point is measured against the quadric (second-order surface) fitted through its nearest
neighbours, itself left out: a plane has a curvature bias (on a nose or a chin true points stand
off their neighbours' plane by more than the matching noise, and went as outliers), a quadric has
none. The points that stay are moved onto that fit (moving least squares: the neighbours average
the matching noise out along the normal, the surface's shape stays). Measured on the issue variant
at full size (benchmarks/bench_matrix.py) against the plane test: accuracy 0.0395 -> 0.0378 mm,
completeness within 1 mm 96.48 -> 96.56 %, F1 at 0.5 mm 96.98 -> 97.06 %.

Normals are re-estimated from each point's neighbourhood (a plane fit is steadier than the
average of per-pixel matcher normals that fusion stores) and turned towards the cameras that
saw the point, so Poisson meshing gets a consistently oriented field.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..validation import at_least, check_fields, positive, require
from .cloud import FusedCloud
from .neighbourhood_fit import plane_normals_of, quadric_heights_of


@dataclass(frozen=True, kw_only=True)
class CleanupOptions:
    # k of the statistical outlier tests (0 = off); a quadric has 6 terms, 24 points fit it 4 times over
    outlier_neighbours: int = 24
    # Two statistics over the k nearest neighbours; a point goes when either is beyond mean + ratio * std:
    # its distance off their fitted quadric (the classic mean-distance test alone also removes the
    # sparse but true points of surfaces seen at grazing angles: measured -6 % recall on the sample)
    outlier_std_ratio: float = 3.0
    # and, for isolated points, their mean distance (0 = off, the default). Sparse is not wrong: on the
    # issue variant at full size (benchmarks/bench_matrix.py) this test at 6 removed 1027 points of which
    # 92.7 % lay within 0.5 mm of the truth and 6 beyond 2 mm, and cost 1.5 points of completeness, all on
    # surface only one pair sees (its points are sparser: one pair's pixels, often one matcher's); floating
    # clusters, which it cannot catch either, are meshing's small parts
    isolated_std_ratio: float = 0.0
    # move the points that stay onto their neighbours' quadric (needs outlier_neighbours > 0)
    project_to_fit: bool = True
    voxel_mm: float = 0.0  # keep one point per voxel of this size (0 = off)
    normal_neighbours: int = 16  # plane fit over this many neighbours (0 = keep fusion's normals)
    chunk: int = 100_000

    def validate(self) -> "CleanupOptions":
        check_fields(self)
        at_least(self, 0, "outlier_neighbours", "voxel_mm", "normal_neighbours", "isolated_std_ratio")
        positive(self, "outlier_std_ratio", "chunk")
        require(self.normal_neighbours == 0 or self.normal_neighbours >= 3, "normal_neighbours",
                "0 (keep fusion's normals) or at least 3 neighbours for a plane", self.normal_neighbours)
        return self

    def to_dict(self) -> dict:
        return asdict(self)


def quadric_offsets(xyz: np.ndarray, k: int, tree: cKDTree | None = None,
                    chunk: int = 100_000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per point: the signed height of the least-squares quadric through its k nearest neighbours
    (itself left out) above the point, along their plane normal; that normal; the neighbours' mean distance.
    ``xyz + normal * height`` is the point moved onto its neighbours' surface."""
    tree = tree or cKDTree(xyz)
    xyz = np.ascontiguousarray(xyz, dtype=np.float64)
    height, spread, normals = np.empty(len(xyz)), np.empty(len(xyz)), np.empty_like(xyz)
    for s in range(0, len(xyz), chunk):
        q = xyz[s:s + chunk]
        d, idx = tree.query(q, k=k + 1, workers=-1)
        height[s:s + chunk], normals[s:s + chunk] = quadric_heights_of(xyz, q, np.ascontiguousarray(idx[:, 1:]))
        spread[s:s + chunk] = d[:, 1:].mean(axis=1)
    return height, normals, spread


def statistical_outliers(xyz: np.ndarray, k: int, std_ratio: float, isolated_ratio: float,
                         tree: cKDTree | None = None, chunk: int = 100_000,
                         fit: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(N,) bool: points unusually far off the quadric of their k nearest neighbours (beyond mean + std_ratio
    std of the points that are not), or (``isolated_ratio`` > 0) unusually isolated. ``fit``: what
    :func:`quadric_offsets` returned for these points, if the caller has it."""
    if k <= 0 or len(xyz) <= k:
        return np.zeros(len(xyz), dtype=bool)
    height, _, spread = fit if fit is not None else quadric_offsets(xyz, k, tree, chunk)
    off = np.abs(height)
    # the outliers must not set their own threshold: a few hundred points mm off the surface inflate the
    # std they are measured against (and hide themselves), so the mean and std are taken again over the
    # points the first threshold keeps. Measured on the issue variant at full size: accuracy 0.0414 ->
    # 0.0386 mm, beyond 2 mm 0.022 -> 0.015 %, for 0.6 points of completeness (benchmarks/bench_matrix.py)
    out = off > off.mean() + std_ratio * off.std()
    inliers = off[~out]
    if len(inliers):
        out |= off > inliers.mean() + std_ratio * inliers.std()
    if isolated_ratio > 0:
        out |= spread > spread.mean() + isolated_ratio * spread.std()
    return out


def voxel_representatives(xyz: np.ndarray, voxel_mm: float) -> np.ndarray:
    """Indices of one point per occupied voxel: the one nearest the voxel's mean."""
    keys = np.floor(xyz / voxel_mm).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    counts = np.bincount(inverse)
    mean = np.stack([np.bincount(inverse, weights=xyz[:, i]) for i in range(3)], axis=1) / counts[:, None]
    dist = np.linalg.norm(xyz - mean[inverse], axis=1)
    order = np.lexsort((dist, inverse))
    first = np.ones(len(order), dtype=bool)
    first[1:] = inverse[order][1:] != inverse[order][:-1]
    return np.sort(order[first])


def plane_normals(xyz: np.ndarray, k: int, tree: cKDTree | None = None, chunk: int = 100_000) -> np.ndarray:
    """(N, 3) unit normals of the least-squares plane through each point's k nearest neighbours (unoriented)."""
    tree = tree or cKDTree(xyz)
    xyz = np.ascontiguousarray(xyz, dtype=np.float64)
    out = np.empty_like(xyz)
    for s in range(0, len(xyz), chunk):
        _, idx = tree.query(xyz[s:s + chunk], k=min(k, len(xyz)), workers=-1)
        out[s:s + chunk] = plane_normals_of(xyz, np.ascontiguousarray(idx.reshape(len(idx), -1)))
    return out


def orient_towards_cameras(cloud: FusedCloud, normals: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Flip each normal to face the mean viewing direction of the cameras that saw the point.

    ``centres`` (I, 3): camera centre per workspace image index. Points without visibility
    keep the side of fusion's own normal (which faces the cameras by construction).
    """
    owner = cloud.point_of_each_view()
    rays = centres[cloud.vis_images] - cloud.xyz[owner]
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    towards = np.zeros_like(cloud.xyz)
    np.add.at(towards, owner, rays)
    none = cloud.visibility_counts() == 0
    towards[none] = cloud.normals[none]
    flip = np.einsum("ij,ij->i", normals, towards) < 0
    return np.where(flip[:, None], -normals, normals)


def clean_cloud(cloud: FusedCloud, centres: np.ndarray, options: CleanupOptions = CleanupOptions()) -> tuple[FusedCloud, dict]:
    """Outlier removal, optional voxel grid, oriented plane-fit normals; returns (cloud, statistics)."""
    options.validate()
    stats = {"input_points": len(cloud)}
    tree = cKDTree(cloud.xyz)
    fit = None
    if options.outlier_neighbours > 0 and len(cloud) > options.outlier_neighbours:
        fit = quadric_offsets(cloud.xyz, options.outlier_neighbours, tree, options.chunk)
    outliers = statistical_outliers(cloud.xyz, options.outlier_neighbours, options.outlier_std_ratio,
                                    options.isolated_std_ratio, tree, options.chunk, fit)
    stats["outliers_removed"] = int(outliers.sum())
    if fit is not None and options.project_to_fit:
        height, normals, _ = fit
        cloud = FusedCloud(cloud.xyz + normals * height[:, None], cloud.normals, cloud.colors, cloud.vis_offsets,
                           cloud.vis_images)
        stats["projected_mm_mean"] = float(np.mean(np.abs(height[~outliers]))) if (~outliers).any() else 0.0
        tree = None
    if outliers.any():
        cloud = cloud.select(~outliers)
        tree = None
    if options.voxel_mm > 0:
        before = len(cloud)
        cloud = cloud.select(voxel_representatives(cloud.xyz, options.voxel_mm))
        stats["voxel_removed"] = before - len(cloud)
        tree = None
    if options.normal_neighbours > 0 and len(cloud) >= 3:
        tree = tree or cKDTree(cloud.xyz)
        normals = plane_normals(cloud.xyz, options.normal_neighbours, tree, options.chunk)
    else:
        normals = cloud.normals
    cloud.normals = orient_towards_cameras(cloud, normals, centres)
    stats["output_points"] = len(cloud)
    return cloud, stats
