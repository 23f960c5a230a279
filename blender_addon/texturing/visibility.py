"""Which surface points each camera sees: from the front, and not behind the surface the camera's
z-buffer holds.

A point is seen when its triangle faces the camera (outward winding, see :mod:`.orientation`)
and it is not deeper than the triangle in front at its pixel. That depth is the front
triangle's plane evaluated along the point's own ray, not the pixel centre's depth: on a slanted
surface the two differ by up to the slope times a pixel, which a tolerance would have to absorb
and which let points behind a grazing silhouette through.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cameras import PinholeCamera
from .raster import depth_buffer


@dataclass(frozen=True, kw_only=True)
class VisibilityOptions:
    # A point is hidden when it lies deeper than the front surface at its pixel by more than this
    # many pixel footprints (the depth spanned by a pixel at the point's distance).
    tolerance_px: float = 1.0
    # Depth jumps between neighbouring pixels (occlusion edges, for the bake's edge weights) are
    # those beyond this many footprints, widened on slanted surfaces up to max_slope.
    jump_px: float = 2.0
    slope_px: float = 1.5
    max_slope: float = 8.0
    # Points whose triangle faces away from the camera, or is seen more edge-on than this cosine,
    # are not seen (a grazing view smears a pixel over a long strip of surface).
    min_cos: float = 0.02


@dataclass(frozen=True)
class DepthMap:
    """A camera's z-buffer: (H,W) float32 depth (inf = background), (H,W) int32 front triangle, and
    the triangles' planes in camera coordinates: plane_normal (m,3), plane_offset (m,) with
    n . x = offset on the triangle."""

    camera: PinholeCamera
    depth: np.ndarray
    triangle: np.ndarray
    plane_normal: np.ndarray | None = None
    plane_offset: np.ndarray | None = None


def render_depth(camera: PinholeCamera, vertices: np.ndarray, faces: np.ndarray) -> DepthMap:
    """Rasterise the mesh (vertices (n,3) world, faces (m,3)) into the camera at its image resolution."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    xy, z = camera.project(v)
    depth, tri = depth_buffer(xy, z, f, camera.width, camera.height)
    cam = camera.to_camera(v)
    a = cam[f[:, 0]]
    normal = np.cross(cam[f[:, 1]] - a, cam[f[:, 2]] - a)
    return DepthMap(camera=camera, depth=depth, triangle=tri, plane_normal=normal,
                    plane_offset=np.einsum("ij,ij->i", normal, a))


@dataclass(frozen=True)
class Projection:
    """Surface points seen from one camera: image points (k,2), depth (k,), cosine of the viewing
    angle (k,) (normal . direction to the camera; negative when the point faces away), and
    whether each point is visible (k,)."""

    uv: np.ndarray
    z: np.ndarray
    cos: np.ndarray
    visible: np.ndarray


def front_depth(depth_map: DepthMap, uv: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                plane_norm: np.ndarray | None = None) -> np.ndarray:
    """(k,) depth of the front surface along the rays through image points uv (k,2) lying in pixels
    (rows, cols): the front triangle's plane there (its z-buffer depth where that plane is seen
    edge-on or unknown); inf on background pixels. ``plane_norm``: the planes' normal lengths (m,),
    where the caller has them (a chunked projection computes them once)."""
    # one flat index instead of (row, column) pairs: the same elements, gathered far faster
    flat = rows * depth_map.depth.shape[1] + cols
    tri = depth_map.triangle.ravel()[flat]
    out = depth_map.depth.ravel()[flat].astype(np.float64)
    if depth_map.plane_normal is None:
        return out
    hit = np.flatnonzero(tri >= 0)
    k_inv = np.linalg.inv(depth_map.camera.K)
    homogeneous = np.empty((len(hit), 3), np.float64)
    homogeneous[:, :2] = uv[hit]
    homogeneous[:, 2] = 1.0
    ray = homogeneous @ k_inv.T  # z = 1
    front = tri[hit]
    n = depth_map.plane_normal[front]
    denom = np.einsum("ij,ij->i", n, ray)
    # each triangle's normal length once, gathered per point (the same numbers as per point)
    norms = np.linalg.norm(depth_map.plane_normal, axis=1) if plane_norm is None else plane_norm
    scale = norms[front] * np.linalg.norm(ray, axis=1)
    ok = np.abs(denom) > 1e-3 * scale  # planes seen within ~0.06 degrees of edge-on keep the z-buffer depth
    out[hit[ok]] = depth_map.plane_offset[front[ok]] / denom[ok]
    return out


PROJECT_CHUNK = 65536  # points per pass of project_points: its dozen temporaries stay in cache


def project_points(depth_map: DepthMap, points: np.ndarray, normals: np.ndarray,
                   options: VisibilityOptions = VisibilityOptions(), face_normals: np.ndarray | None = None
                   ) -> Projection:
    """Project surface points (k,3) with unit normals (k,3) (outward: interpolated vertex normals) and
    test them against the camera.

    Visible = in front of the camera, inside the image, on a triangle facing the camera
    (``face_normals`` (k,3), the points' triangles' outward normals; ``normals`` if not given) at
    more than ``min_cos``, and not deeper than the front surface at its pixel by more than
    ``tolerance_px`` footprints. ``cos`` is normal . view direction (signed).

    Millions of points (an atlas's texels) go through in chunks: each point's arithmetic is its own,
    and a chunk's temporaries are reused from cache instead of streamed through memory.
    """
    points = np.asarray(points)
    norms = None if depth_map.plane_normal is None else np.linalg.norm(depth_map.plane_normal, axis=1)
    if len(points) <= PROJECT_CHUNK:
        return _project_chunk(depth_map, points, normals, options, face_normals, norms)
    parts = [_project_chunk(depth_map, points[s:s + PROJECT_CHUNK], normals[s:s + PROJECT_CHUNK], options,
                            None if face_normals is None else face_normals[s:s + PROJECT_CHUNK], norms)
             for s in range(0, len(points), PROJECT_CHUNK)]
    return Projection(uv=np.concatenate([p.uv for p in parts]), z=np.concatenate([p.z for p in parts]),
                      cos=np.concatenate([p.cos for p in parts]), visible=np.concatenate([p.visible for p in parts]))


def _project_chunk(depth_map: DepthMap, points: np.ndarray, normals: np.ndarray, options: VisibilityOptions,
                   face_normals: np.ndarray | None, plane_norm: np.ndarray | None) -> Projection:
    cam = depth_map.camera
    uv, z = cam.project(points)
    view = cam.centre.astype(points.dtype) - points
    dist = np.sqrt(np.einsum("ij,ij->i", view, view))
    cos = np.einsum("ij,ij->i", normals, view) / np.maximum(dist, 1e-30)
    facing = cos if face_normals is None else np.einsum("ij,ij->i", face_normals, view) / np.maximum(
        dist * np.linalg.norm(face_normals, axis=1), 1e-30)
    col = np.floor(uv[:, 0])
    row = np.floor(uv[:, 1])
    inside = (z > 0) & (facing > options.min_cos) & (col >= 0) & (row >= 0) & (col < cam.width) & (row < cam.height)
    idx = np.flatnonzero(inside)
    ci, ri = col[idx].astype(np.int64), row[idx].astype(np.int64)
    front = front_depth(depth_map, uv[idx].astype(np.float64), ri, ci, plane_norm)
    tol = z[idx] / cam.K[0, 0] * options.tolerance_px + 1e-6 * z[idx]
    visible = np.zeros(len(points), dtype=bool)
    visible[idx] = z[idx] <= front + tol
    return Projection(uv=uv, z=z, cos=cos, visible=visible)
