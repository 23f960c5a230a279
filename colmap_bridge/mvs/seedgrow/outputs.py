"""Rectified results back in each camera's undistorted image, in COLMAP's dense-map convention."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ...workspace.maps import map_path, write_map
from ...meshio import write_ply
from . import kernels
from ...workspace import View
from .rectify import RectifiedPair

KIND = "seedgrow"


def camera_maps(view: View, rect_R: np.ndarray, K_rect: np.ndarray, z_rect: np.ndarray, confidence: np.ndarray):
    """Depth (camera z), normal (camera frame, facing the camera) and confidence maps on the
    view's own pixel grid from a rectified depth map (nan = none). Depth-map pixel (col, row)
    is the ray K^-1 (col, row, 1), as COLMAP's dense maps index it."""
    h, w = view.image.shape
    cols, rows = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = np.stack([cols, rows, np.ones_like(cols)], -1) @ np.linalg.inv(view.K).T
    rr = rays @ rect_R.T
    u = (K_rect[0, 0] * rr[..., 0] / rr[..., 2] + K_rect[0, 2]).astype(np.float32)
    v = (K_rect[1, 1] * rr[..., 1] / rr[..., 2] + K_rect[1, 2]).astype(np.float32)
    z = _sample(z_rect, u, v)
    depth = z / rr[..., 2]
    valid = np.isfinite(depth) & (depth > 0)
    normal_rect = rect_normals(K_rect, z_rect)
    normal = np.stack([_nearest(normal_rect[..., k], u, v) for k in range(3)], -1) @ rect_R  # rect -> camera
    conf = _nearest(confidence, u, v)
    valid &= np.isfinite(normal).all(-1) & np.isfinite(conf)
    return (np.where(valid, depth, 0).astype(np.float32), np.where(valid[..., None], normal, 0).astype(np.float32),
            np.where(valid, np.clip(conf, 0, 1), 0).astype(np.float32))


def depth_on_pixels(view: View, rect_R: np.ndarray, K_rect: np.ndarray, z_rect: np.ndarray) -> np.ndarray:
    """Camera depth (z, nan = none) of each image pixel (col, row) of ``view`` in array-index
    convention (the surface the pixel holds, K_index^-1 (col, row, 1)), from a rectified map: for
    scoring against per-pixel ground truth such as a disparity image."""
    h, w = view.image.shape
    cols, rows = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rr = np.stack([cols, rows, np.ones_like(cols)], -1) @ np.linalg.inv(view.K_index).T @ rect_R.T
    u = (K_rect[0, 0] * rr[..., 0] / rr[..., 2] + K_rect[0, 2]).astype(np.float32)
    v = (K_rect[1, 1] * rr[..., 1] / rr[..., 2] + K_rect[1, 2]).astype(np.float32)
    return _sample(z_rect, u, v) / rr[..., 2]


def _remap(img: np.ndarray, u: np.ndarray, v: np.ndarray, interpolation: int) -> np.ndarray:
    return cv2.remap(img.astype(np.float32), u, v, interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def _nearest(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    finite = np.isfinite(img)
    val = _remap(np.where(finite, img, 0), u, v, cv2.INTER_NEAREST)
    return np.where(_remap(finite, u, v, cv2.INTER_NEAREST) > 0.5, val, np.nan)


def _sample(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear where every neighbour that carries weight is finite (no blending across the edge
    of the surface), else the nearest value."""
    finite = np.isfinite(img)
    val = _remap(np.where(finite, img, 0), u, v, cv2.INTER_LINEAR)
    weight = _remap(finite, u, v, cv2.INTER_LINEAR)
    return np.where(weight > 0.999, val, _nearest(img, u, v)).astype(np.float64)


def rect_normals(K: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Unit normals (rectified frame, facing the camera) of a rectified depth map from central
    differences of its points, one-sided at the edge of the surface; nan where neither exists."""
    out = np.empty(z.shape + (3,))
    kernels.rect_normals(K, np.ascontiguousarray(z, dtype=np.float64), out)
    return out


def write_camera_maps(workspace: Path, view: View, depth: np.ndarray, normal: np.ndarray, confidence: np.ndarray) -> None:
    write_map(map_path(workspace, view.name, KIND, "normal"), normal)
    write_map(map_path(workspace, view.name, KIND, "confidence"), confidence)
    # depth last: its presence marks the camera's maps complete
    write_map(map_path(workspace, view.name, KIND), depth)


def pair_points(pair: RectifiedPair, z_rect: np.ndarray, confidence: np.ndarray):
    """World points (N,3) of a rectified depth map with their grey level and confidence."""
    ys, xs = np.nonzero(np.isfinite(z_rect))
    z = z_rect[ys, xs]
    K = pair.K
    local = np.stack([(xs - K[0, 2]) / K[0, 0] * z, (ys - K[1, 2]) / K[1, 1] * z, z], -1)
    world = local @ pair.rect_from_world + pair.ref.centre
    return world, pair.ref_image[ys, xs], confidence[ys, xs]


def write_pair_ply(path: Path, pair: RectifiedPair, z_rect: np.ndarray, confidence: np.ndarray, normals=None) -> Path:
    points, grey, conf = pair_points(pair, z_rect, confidence)
    g = np.clip(grey, 0, 255).astype(np.uint8)
    props = {"red": g, "green": g, "blue": g, "confidence": conf.astype(np.float32)}
    return write_ply(path, points, vertex_props=props, comments=("colmap-bridge seed-and-grow, world mm",))
