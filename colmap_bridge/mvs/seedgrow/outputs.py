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


def _rays(view: View, rect_R: np.ndarray, K_rect: np.ndarray, K_view: np.ndarray):
    """The rectified pixel (u, v) each pixel (col, row) of ``view`` sees (``K_view`` its pixel
    convention) and the rectified z of its ray K_view^-1 (col, row, 1). The rotation between the
    two pinholes is a homography, so each is a sum of a column and a row term."""
    h, w = view.image.shape
    M = rect_R @ np.linalg.inv(K_view)
    cols = np.arange(w, dtype=np.float64)[None, :]
    rows = np.arange(h, dtype=np.float64)[:, None]
    rr = [M[k, 0] * cols + (M[k, 1] * rows + M[k, 2]) for k in range(3)]
    u = (K_rect[0, 0] * rr[0] / rr[2] + K_rect[0, 2]).astype(np.float32)
    v = (K_rect[1, 1] * rr[1] / rr[2] + K_rect[1, 2]).astype(np.float32)
    return u, v, rr[2]


def camera_maps(view: View, rect_R: np.ndarray, K_rect: np.ndarray, z_rect: np.ndarray, confidence: np.ndarray,
                normal_rect: np.ndarray | None = None):
    """Depth (camera z), normal (camera frame, facing the camera) and confidence maps on the
    view's own pixel grid from a rectified depth map (nan = none; ``normal_rect``: its
    rect_normals where known). Depth-map pixel (col, row) is the ray K^-1 (col, row, 1), as
    COLMAP's dense maps index it."""
    u, v, rz = _rays(view, rect_R, K_rect, view.K)
    depth = _sample(z_rect, u, v) / rz
    # normal and confidence of the nearest rectified pixel
    normal_rect = rect_normals(K_rect, z_rect) if normal_rect is None else normal_rect
    out = (np.empty(u.shape, np.float32), np.empty(u.shape + (3,), np.float32), np.empty(u.shape, np.float32))
    kernels.camera_fields(depth, np.ascontiguousarray(normal_rect, np.float64), np.ascontiguousarray(confidence, np.float64),
                          u, v, np.ascontiguousarray(rect_R, np.float64), *out)
    return out


def depth_on_pixels(view: View, rect_R: np.ndarray, K_rect: np.ndarray, z_rect: np.ndarray) -> np.ndarray:
    """Camera depth (z, nan = none) of each image pixel (col, row) of ``view`` in array-index
    convention (the surface the pixel holds, K_index^-1 (col, row, 1)), from a rectified map: for
    scoring against per-pixel ground truth such as a disparity image."""
    u, v, rz = _rays(view, rect_R, K_rect, view.K_index)
    return _sample(z_rect, u, v) / rz


def _remap(img: np.ndarray, u: np.ndarray, v: np.ndarray, interpolation: int) -> np.ndarray:
    return cv2.remap(img.astype(np.float32), u, v, interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def _nearest(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The nearest pixel's value (as cv2.remap's INTER_NEAREST picks it, float32), nan where it is
    not finite or outside."""
    out = np.empty(u.shape, np.float32)
    kernels.nearest(np.ascontiguousarray(img, np.float64), u, v, out)
    return out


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
