"""Triangle meshes rasterised into pinhole cameras: nearest and farthest depth per pixel.

The nearest depth (with the triangle it comes from) renders a surface as a depth map; nearest
and farthest together give, for a closed mesh, the stretch of each pixel's ray that the mesh's
volume may hold.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .cameras import PinholeCamera


@njit(cache=True)
def _raster(uv, z, faces, width, height, offset, near, far, ids):
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        if z[a] <= 0 or z[b] <= 0 or z[c] <= 0:
            continue
        ax, ay = uv[a, 0], uv[a, 1]
        bx, by = uv[b, 0], uv[b, 1]
        cx, cy = uv[c, 0], uv[c, 1]
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        if area == 0.0:
            continue
        x0 = max(int(np.ceil(min(ax, bx, cx) - offset)), 0)
        x1 = min(int(np.floor(max(ax, bx, cx) - offset)), width - 1)
        y0 = max(int(np.ceil(min(ay, by, cy) - offset)), 0)
        y1 = min(int(np.floor(max(ay, by, cy) - offset)), height - 1)
        eps = -1e-9
        for row in range(y0, y1 + 1):
            py = row + offset
            for col in range(x0, x1 + 1):
                px = col + offset
                w0 = ((bx - px) * (cy - py) - (by - py) * (cx - px)) / area
                w1 = ((cx - px) * (ay - py) - (cy - py) * (ax - px)) / area
                w2 = 1.0 - w0 - w1
                if w0 < eps or w1 < eps or w2 < eps:
                    continue
                depth = 1.0 / (w0 / z[a] + w1 / z[b] + w2 / z[c])
                if depth < near[row, col]:
                    near[row, col] = depth
                    ids[row, col] = f
                if depth > far[row, col]:
                    far[row, col] = depth


def _project(camera: PinholeCamera, vertices: np.ndarray):
    uv, z = camera.project(np.asarray(vertices, dtype=np.float64))
    return np.ascontiguousarray(np.nan_to_num(uv, nan=-1e9, posinf=1e9, neginf=-1e9)), np.ascontiguousarray(z)


def rasterize(camera: PinholeCamera, vertices: np.ndarray, faces: np.ndarray, *, pixel_offset: float = 0.5
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(near, far, face id of the nearest): (H, W) depths along the optical axis in mm (0 where no
    triangle covers the pixel) and int64 ids (-1 there). ``pixel_offset``: where pixel (col, row)
    samples the image plane, 0.5 for its centre (COLMAP's image convention), 0.0 for COLMAP's
    dense maps."""
    uv, z = _project(camera, vertices)
    h, w = camera.height, camera.width
    near = np.full((h, w), np.inf)
    far = np.zeros((h, w))
    ids = np.full((h, w), -1, np.int64)
    _raster(uv, z, np.ascontiguousarray(faces, dtype=np.int64), w, h, float(pixel_offset), near, far, ids)
    near[ids < 0] = 0.0
    return near, far, ids


def depth_range_maps(camera: PinholeCamera, vertices: np.ndarray, faces: np.ndarray, *, pixel_offset: float = 0.5
                     ) -> tuple[np.ndarray, np.ndarray]:
    near, far, _ = rasterize(camera, vertices, faces, pixel_offset=pixel_offset)
    return near, far
