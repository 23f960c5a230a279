"""What the volumes are for, as plain functions over arrays: bounding each image's depth search,
dropping fused points and mesh faces the hull rules out, and turning a carved volume into depth
maps that fusion can take as one more (low-confidence) source.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..meshio import write_ply
from .cameras import PinholeCamera
from .carve import CarveResult
from .hull import VisualHull
from .raster import rasterize


def depth_bounds(hull: VisualHull, camera: PinholeCamera, *, tolerance_mm: float | None = None,
                 pixel_offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel (near, far) depth range (mm, float32) of ``camera``'s rays through the hull dilated
    by ``tolerance_mm`` (default: the hull's); 0 where a ray misses it, which a matcher should skip.
    ``pixel_offset`` 0.0 matches COLMAP's depth maps (rays through integer pixel coordinates)."""
    near, far = hull.depth_ranges(camera, tolerance_mm, pixel_offset=pixel_offset)
    return near.astype(np.float32), far.astype(np.float32)


def points_in_hull(hull: VisualHull, points: np.ndarray, tolerance_mm: float) -> np.ndarray:
    """(N,) bool: fused points to keep, those inside the hull dilated by ``tolerance_mm``. A point
    ``d`` mm outside the hull has a field of at least ``-d``, so no point within the tolerance of
    the hull (and so of the true surface, which the hull holds) is dropped."""
    return hull.contains(np.asarray(points, dtype=np.float64).reshape(-1, 3), tolerance_mm)


def trim_mesh(hull: VisualHull, vertices: np.ndarray, faces: np.ndarray, tolerance_mm: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """The mesh without the faces that leave the dilated hull (any corner outside), and without the
    vertices no face uses any more: Poisson's bubbles and skirts beyond the subject go."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    keep_v = hull.contains(vertices, tolerance_mm)
    kept = faces[keep_v[faces].all(axis=1)]
    used = np.zeros(len(vertices), bool)
    used[kept.ravel()] = True
    remap = np.cumsum(used) - 1
    return vertices[used], remap[kept]


def write_hull_mesh(path: str | Path, hull: VisualHull, offset_mm: float = 0.0) -> Path:
    """``hull.ply``: the hull's watertight mesh (mm), written atomically."""
    verts, faces = hull.mesh(offset_mm)
    return write_ply(path, verts, faces, comments=(
        "colmap-bridge visual hull, world millimetres", f"voxel {hull.voxel_mm:g} mm, dilated {offset_mm:g} mm"))


def carve_depth_maps(result: CarveResult, cameras: list[PinholeCamera], *, pixel_offset: float = 0.0
                     ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per camera, the carved surface as COLMAP-style maps: depth (H, W) float32 mm (0 where none)
    and normal (H, W, 3) float32 in camera coordinates, facing the camera."""
    verts, faces = result.mesh()
    tri = verts[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    out = []
    for cam in cameras:
        near, _, ids = rasterize(cam, verts, faces, pixel_offset=pixel_offset)
        hit = ids >= 0
        normal = np.zeros(near.shape + (3,), np.float32)
        nc = n[ids[hit]] @ cam.R.T
        nc *= np.where(nc[:, 2:3] > 0, -1.0, 1.0)  # towards the camera
        normal[hit] = nc
        out.append((near.astype(np.float32), normal))
    return out
