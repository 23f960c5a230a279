"""Z-buffer rasterisation of a triangle mesh into any calibrated camera, exact depth per pixel.

Triangles are rasterised in the camera's own (distorted) pixel space to find which triangle
each pixel sees; the depth is then the exact intersection of that pixel's ray with the
triangle's plane, so lens distortion and perspective are both exact.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..calibration.camera import CalibratedCamera


@njit(cache=True)
def _raster(uv, z, faces, width, height, offset, zbuf, ids, far, slack=0.0):
    """Nearest depth and its face per pixel into ``zbuf``/``ids``; the farthest depth into ``far``.
    ``slack`` > 0 lets pixel centres on a shared edge fall in both triangles (no rounding cracks)."""
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        if z[a] <= 0 or z[b] <= 0 or z[c] <= 0:
            continue
        ax, ay = uv[a, 0], uv[a, 1]
        bx, by = uv[b, 0], uv[b, 1]
        cx, cy = uv[c, 0], uv[c, 1]
        if not (np.isfinite(ax) and np.isfinite(bx) and np.isfinite(cx) and np.isfinite(ay) and np.isfinite(by) and np.isfinite(cy)):
            continue
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        if area == 0.0:
            continue
        x0 = max(int(np.ceil(min(ax, bx, cx) - offset)), 0)
        x1 = min(int(np.floor(max(ax, bx, cx) - offset)), width - 1)
        y0 = max(int(np.ceil(min(ay, by, cy) - offset)), 0)
        y1 = min(int(np.floor(max(ay, by, cy) - offset)), height - 1)
        for row in range(y0, y1 + 1):
            py = row + offset
            for col in range(x0, x1 + 1):
                px = col + offset
                w0 = ((bx - px) * (cy - py) - (by - py) * (cx - px)) / area
                w1 = ((cx - px) * (ay - py) - (cy - py) * (ax - px)) / area
                w2 = 1.0 - w0 - w1
                if w0 < -slack or w1 < -slack or w2 < -slack:
                    continue
                depth = 1.0 / (w0 / z[a] + w1 / z[b] + w2 / z[c])
                if depth < zbuf[row, col]:
                    zbuf[row, col] = depth
                    ids[row, col] = f
                if depth > far[row, col]:
                    far[row, col] = depth


def rasterize(camera: CalibratedCamera, vertices: np.ndarray, faces: np.ndarray, *, pixel_offset: float = 0.5):
    """((H, W) float64 depth in mm, 0 where no surface; (H, W) int64 face index, -1 where none).

    ``pixel_offset`` is where pixel (col, row) samples the image: 0.5 for its centre in COLMAP's
    convention (raw images), 0.0 for COLMAP's dense maps (rays through integer pixels).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    uv, z = camera.project(vertices)
    h, w = camera.height, camera.width
    zbuf = np.full((h, w), np.inf)
    ids = np.full((h, w), -1, dtype=np.int64)
    _raster(np.ascontiguousarray(uv), z, faces, w, h, float(pixel_offset), zbuf, ids, np.zeros((h, w)))
    depth = np.zeros((h, w))
    hit = ids >= 0
    rows, cols = np.nonzero(hit)
    rays = np.hstack([camera.pixels_to_normalized(np.stack([cols + pixel_offset, rows + pixel_offset], axis=1)),
                      np.ones((len(rows), 1))])
    tri = camera.world_to_camera(vertices)[faces[ids[hit]]]  # (M, 3, 3) in camera coordinates
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.einsum("ij,ij->i", n, tri[:, 0]) / np.einsum("ij,ij->i", n, rays)
    depth[rows, cols] = np.where(np.isfinite(t) & (t > 0), t, zbuf[rows, cols])  # rays have z = 1: t is depth
    return depth, ids


def visible_faces(camera: CalibratedCamera, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) bool: faces that own at least one pixel of the camera's image."""
    _, ids = rasterize(camera, vertices, faces)
    seen = np.zeros(len(faces), dtype=bool)
    seen[ids[ids >= 0]] = True
    return seen
