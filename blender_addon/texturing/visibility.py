"""Which surface points each camera sees: z-buffer the mesh into the camera, compare depths."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cameras import PinholeCamera
from .raster import depth_buffer


@dataclass(frozen=True, kw_only=True)
class VisibilityOptions:
    # A point is visible if it lies no deeper than the z-buffer plus this many pixel footprints,
    # widened on slanted surfaces (the z-buffer holds the depth at the pixel centre, not at the point).
    tolerance_px: float = 2.0
    slope_px: float = 1.5
    max_slope: float = 8.0


@dataclass(frozen=True)
class DepthMap:
    """A camera's z-buffer: (H,W) float32 depth (inf = background) and (H,W) int32 front triangle."""

    camera: PinholeCamera
    depth: np.ndarray
    triangle: np.ndarray


def render_depth(camera: PinholeCamera, vertices: np.ndarray, faces: np.ndarray) -> DepthMap:
    """Rasterise the mesh (vertices (n,3) world, faces (m,3)) into the camera at its image resolution."""
    xy, z = camera.project(np.asarray(vertices, dtype=np.float64))
    depth, tri = depth_buffer(xy, z, faces, camera.width, camera.height)
    return DepthMap(camera=camera, depth=depth, triangle=tri)


@dataclass(frozen=True)
class Projection:
    """Surface points seen from one camera: image points (k,2), depth (k,), cosine of the viewing
    angle (k,) (|normal . direction to the camera|), and whether each point is visible (k,)."""

    uv: np.ndarray
    z: np.ndarray
    cos: np.ndarray
    visible: np.ndarray


def project_points(depth_map: DepthMap, points: np.ndarray, normals: np.ndarray,
                   options: VisibilityOptions = VisibilityOptions()) -> Projection:
    """Project surface points (k,3) with unit normals (k,3) and test them against the z-buffer.

    Visible = in front of the camera, not seen edge-on, inside the image and not behind the
    surface the z-buffer holds at that pixel. ``cos`` is |normal . view direction|.
    """
    cam = depth_map.camera
    uv, z = cam.project(points)
    view = cam.centre.astype(points.dtype) - points
    dist = np.sqrt(np.einsum("ij,ij->i", view, view))
    # Two-sided: meshes from reconstruction do not promise a consistent winding, and the z-buffer
    # already tells the near side from the far one.
    cos = np.abs(np.einsum("ij,ij->i", normals, view)) / np.maximum(dist, 1e-30)
    col = np.floor(uv[:, 0])
    row = np.floor(uv[:, 1])
    inside = (z > 0) & (cos > 0) & (col >= 0) & (row >= 0) & (col < cam.width) & (row < cam.height)
    idx = np.flatnonzero(inside)
    ci, ri = col[idx].astype(np.int64), row[idx].astype(np.int64)
    front = depth_map.depth[ri, ci]
    footprint = z[idx] / cam.K[0, 0]
    c = np.clip(cos[idx], 1e-3, 1.0)
    tan = np.minimum(np.sqrt(1.0 - c * c) / c, options.max_slope)
    tol = footprint * (options.tolerance_px + options.slope_px * tan)
    visible = np.zeros(len(points), dtype=bool)
    visible[idx] = z[idx] <= front + tol
    return Projection(uv=uv, z=z, cos=cos, visible=visible)
