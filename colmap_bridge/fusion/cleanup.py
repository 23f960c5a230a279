"""Fused cloud cleanup (seed step 13): statistical outliers, optional voxel grid, normals.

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


@dataclass(frozen=True, kw_only=True)
class CleanupOptions:
    outlier_neighbours: int = 16  # k of the statistical outlier tests (0 = off)
    # Two statistics over the k nearest neighbours; a point goes when either is beyond mean + ratio * std:
    # its distance off their fitted plane (the classic mean-distance test alone also removes the
    # sparse but true points of surfaces seen at grazing angles: measured -6 % recall on the sample)
    outlier_std_ratio: float = 3.0
    # and, for isolated points, their mean distance (0 = off, the default). Sparse is not wrong: on the
    # issue variant at full size (benchmarks/bench_matrix.py) this test at 6 removed 1027 points of which
    # 92.7 % lay within 0.5 mm of the truth and 6 beyond 2 mm, and cost 1.5 points of completeness, all on
    # surface only one pair sees (its points are sparser: one pair's pixels, often one matcher's); floating
    # clusters, which it cannot catch either, are meshing's small parts
    isolated_std_ratio: float = 0.0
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


def statistical_outliers(xyz: np.ndarray, k: int, std_ratio: float, isolated_ratio: float,
                         tree: cKDTree | None = None, chunk: int = 100_000) -> np.ndarray:
    """(N,) bool: points unusually far off the plane of their k nearest neighbours (beyond mean + std_ratio
    std of the points that are not), or (``isolated_ratio`` > 0) unusually isolated."""
    if k <= 0 or len(xyz) <= k:
        return np.zeros(len(xyz), dtype=bool)
    tree = tree or cKDTree(xyz)
    off = np.empty(len(xyz))
    spread = np.empty(len(xyz))
    for s in range(0, len(xyz), chunk):
        d, idx = tree.query(xyz[s:s + chunk], k=k + 1, workers=-1)
        nb = xyz[idx[:, 1:]]
        centre = nb.mean(axis=1)
        normal = _smallest_axis(nb - centre[:, None])
        off[s:s + chunk] = np.abs(np.einsum("ij,ij->i", xyz[s:s + chunk] - centre, normal))
        spread[s:s + chunk] = d[:, 1:].mean(axis=1)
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


def _smallest_axis(centred: np.ndarray) -> np.ndarray:
    """(N, 3) unit direction of least spread of each (N, k, 3) neighbourhood (the plane normal)."""
    _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", centred, centred))
    return vecs[:, :, 0]  # eigenvalues ascending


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
    out = np.empty_like(xyz)
    for s in range(0, len(xyz), chunk):
        _, idx = tree.query(xyz[s:s + chunk], k=min(k, len(xyz)), workers=-1)
        out[s:s + chunk] = _smallest_axis(xyz[idx] - xyz[idx].mean(axis=1, keepdims=True))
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
    outliers = statistical_outliers(cloud.xyz, options.outlier_neighbours, options.outlier_std_ratio,
                                    options.isolated_std_ratio, tree, options.chunk)
    stats["outliers_removed"] = int(outliers.sum())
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
