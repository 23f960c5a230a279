"""A stand-in second matcher for fusion tests and benchmarks: ground-truth depth maps with noise,
holes and outliers, written under seed-and-grow's names (tests/test_fusion_maps.py checks it is
what it claims to be). It exercises fusion of two sources; it says nothing about seed-and-grow's
own accuracy.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from colmap_bridge.evaluate.raster import rasterize
from colmap_bridge.workspace import DenseWorkspace, View


@dataclass(frozen=True)
class StandIn:
    noise_mm: float = 0.06
    hole_share: float = 0.03  # share of pixels lost in blobs
    outlier_share: float = 0.01  # pixels moved off the surface (low confidence)
    outlier_mm: tuple[float, float] = (2.0, 6.0)
    seed: int = 0


def map_size(workspace: Path, name: str) -> tuple[int, int]:
    """(width, height) of the PatchMatch map of ``name`` (the size every matcher must match)."""
    d = DenseWorkspace(workspace).read_map(name, "geometric")
    return d.shape[1], d.shape[0]


def mesh_truth(vertices: np.ndarray, faces: np.ndarray):
    """Truth from a mesh: view -> (depth (H, W), camera-frame normals (H, W, 3) facing the camera)."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-12)

    def truth(view: View):
        depth, ids = rasterize(view.calibrated(), vertices, faces, pixel_offset=0.0)
        n = np.zeros(depth.shape + (3,))
        hit = ids >= 0
        n[hit] = fn[ids[hit]] @ view.R.T
        rows, cols = np.nonzero(hit)
        rays = np.stack([cols, rows, np.ones_like(cols)], 1) @ np.linalg.inv(view.K).T
        n[rows, cols] *= np.where(np.einsum("ij,ij->i", rays, n[rows, cols]) > 0, -1.0, 1.0)[:, None]
        return depth, n
    return truth


def ellipsoid_truth(scene):
    """Truth from samples.synthetic's analytic ellipsoid."""
    def truth(view: View):
        h, w = view.height, view.width
        rows, cols = np.mgrid[0:h, 0:w]
        rays = np.stack([cols.ravel(), rows.ravel(), np.ones(h * w)], axis=1) @ np.linalg.inv(view.K).T
        dirs = rays @ view.R
        t = scene.intersect(view.centre, dirs)
        hit = np.isfinite(t)
        depth = np.where(hit, t, 0.0)  # rays have camera z = 1: t is depth
        n = np.zeros((h * w, 3))
        n[hit] = scene.normal(view.centre + dirs[hit] * t[hit, None]) @ view.R.T
        return depth.reshape(h, w), n.reshape(h, w, 3)
    return truth


def write_standin_maps(workspace: Path, truth, spec: StandIn = StandIn(), *, kind: str = "seedgrow") -> dict[str, float]:
    """Noisy truth for the vertical pairs' cameras, what the partner also sees, as ``<image>.<kind>.bin``
    maps with confidence; returns the valid share per image."""
    ws = DenseWorkspace(workspace)
    views = {v.name: v for v in ws.views()}
    config = ws.sources
    rng = np.random.default_rng(spec.seed)
    shares = {}
    scaled = {n: views[n].scaled(*map_size(workspace, n)) for n in config}
    truths = {n: truth(v) for n, v in scaled.items()}
    for name, sources in config.items():
        view, partner = scaled[name], scaled[sources[0]]  # the vertical partner comes first
        depth, normal = truths[name]
        # what the partner sees too: back-project, project into the partner, compare with its truth
        rows, cols = np.nonzero(depth > 0)
        pts = (np.stack([cols, rows, np.ones_like(cols)], 1) @ np.linalg.inv(view.K).T * depth[rows, cols, None]
               - view.t) @ view.R
        uv, z = partner.project(pts)
        c, r = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
        inside = (c >= 0) & (r >= 0) & (c < partner.width) & (r < partner.height) & (z > 0)
        pd = np.zeros(len(z))
        pd[inside] = truths[sources[0]][0][r[inside], c[inside]]
        seen = np.zeros(depth.shape, bool)
        seen[rows, cols] = inside & (np.abs(pd - z) < 0.005 * z)
        holes = cv2.GaussianBlur(rng.random(depth.shape).astype(np.float32), (0, 0), 6)
        holes = holes < np.quantile(holes, spec.hole_share)
        valid = seen & ~holes
        d = np.where(valid, depth + rng.normal(0, spec.noise_mm, depth.shape), 0.0)
        conf = np.where(valid, rng.uniform(0.5, 1.0, depth.shape), 0.0)
        out = valid & (rng.random(depth.shape) < spec.outlier_share)
        d[out] += rng.uniform(*spec.outlier_mm, out.sum()) * rng.choice([-1, 1], out.sum())
        conf[out] = rng.uniform(0.02, 0.15, out.sum())
        n = np.where(valid[..., None], normal, 0.0)
        ws.write_map(name, kind, n, "normal")
        ws.write_map(name, kind, conf, "confidence")
        ws.write_map(name, kind, d)
        shares[name] = float(valid.mean())
    return shares
