"""Triangle meshes rasterised into pinhole cameras: nearest and farthest depth per pixel.

The nearest depth (with the triangle it comes from) renders a surface as a depth map; nearest
and farthest together give, for a closed mesh, the stretch of each pixel's ray that the mesh's
volume may hold.
"""
from __future__ import annotations

import numpy as np

from ..evaluate.raster import _raster
from .cameras import PinholeCamera


def _project(camera: PinholeCamera, vertices: np.ndarray):
    uv, z = camera.project(np.asarray(vertices, dtype=np.float64))
    return np.ascontiguousarray(uv), np.ascontiguousarray(z)  # the kernel skips non-finite corners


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
    # closed meshes must have no cracks: a pixel between two triangles belongs to both
    _raster(uv, z, np.ascontiguousarray(faces, dtype=np.int64), w, h, float(pixel_offset), near, ids, far, 1e-9)
    near[ids < 0] = 0.0
    return near, far, ids


def depth_range_maps(camera: PinholeCamera, vertices: np.ndarray, faces: np.ndarray, *, pixel_offset: float = 0.5
                     ) -> tuple[np.ndarray, np.ndarray]:
    near, far, _ = rasterize(camera, vertices, faces, pixel_offset=pixel_offset)
    return near, far
