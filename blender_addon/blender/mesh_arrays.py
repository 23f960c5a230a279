"""Blender meshes to and from numpy arrays, without per-element Python loops (foreach_get/set)."""
from __future__ import annotations

import bpy
import numpy as np


def mesh_from_arrays(name: str, vertices: np.ndarray, faces: np.ndarray | None = None, *,
                     corner_uv: np.ndarray | None = None, vertex_colors: np.ndarray | None = None,
                     color_name: str = "Col") -> bpy.types.Mesh:
    """A new mesh datablock from (n,3) vertices, optional (m,3) triangles, per-corner UVs (m*3,2)
    and per-vertex colours (n,3|4) in 0..1 (stored as a float colour attribute on points)."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1, 3)
    faces = np.zeros((0, 3), np.int32) if faces is None else np.ascontiguousarray(faces, np.int32).reshape(-1, 3)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", vertices.ravel())
    if len(faces):
        mesh.loops.add(faces.size)
        mesh.loops.foreach_set("vertex_index", faces.ravel())
        mesh.polygons.add(len(faces))
        mesh.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3, dtype=np.int32))
    if corner_uv is not None:
        layer = mesh.uv_layers.new(name="UVMap")
        layer.data.foreach_set("uv", np.ascontiguousarray(corner_uv, np.float32).ravel())
    if vertex_colors is not None:
        colors = np.ones((len(vertices), 4), np.float32)
        given = np.asarray(vertex_colors, np.float32).reshape(len(vertices), -1)
        colors[:, : given.shape[1]] = given
        attr = mesh.color_attributes.new(color_name, "FLOAT_COLOR", "POINT")
        attr.data.foreach_set("color", colors.ravel())
    mesh.update(calc_edges=True)
    mesh.validate(clean_customdata=False)
    return mesh


def _fan_loops(mesh: bpy.types.Mesh) -> np.ndarray:
    """(m,3) loop (corner) indices of the triangles that fan each polygon from its first corner."""
    starts = np.empty(len(mesh.polygons), np.int32)
    sizes = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    mesh.polygons.foreach_get("loop_total", sizes)
    fans = np.maximum(sizes - 2, 0)  # n-2 triangles per n-gon
    poly = np.repeat(np.arange(len(starts)), fans)
    k = np.arange(fans.sum()) - np.repeat(np.cumsum(fans) - fans, fans)
    base = starts[poly]
    return np.stack([base, base + k + 1, base + k + 2], axis=1).astype(np.int64)


def arrays_from_mesh(mesh: bpy.types.Mesh) -> tuple[np.ndarray, np.ndarray]:
    """(n,3) float64 vertices and (m,3) int triangles; polygons with more corners are fanned."""
    vertices = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", vertices)
    corners = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", corners)
    tris = corners[_fan_loops(mesh)]
    return vertices.reshape(-1, 3).astype(np.float64), tris.astype(np.int64)


def corner_uv_from_mesh(mesh: bpy.types.Mesh, layer: str | None = None) -> np.ndarray | None:
    """(m*3,2) UVs of the triangles of :func:`arrays_from_mesh` (same fan, same order), from the
    named or active UV layer; None if the mesh has no UV layer."""
    uv_layer = mesh.uv_layers.get(layer) if layer else mesh.uv_layers.active
    if uv_layer is None:
        return None
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    uv_layer.data.foreach_get("uv", uv)
    return uv.reshape(-1, 2)[_fan_loops(mesh).ravel()]


def replace_geometry(mesh: bpy.types.Mesh, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Swap a mesh's geometry in place (keeps the datablock, its users and materials)."""
    fresh = mesh_from_arrays("__tmp__", vertices, faces)
    import bmesh

    bm = bmesh.new()
    bm.from_mesh(fresh)
    bm.to_mesh(mesh)
    bm.free()
    bpy.data.meshes.remove(fresh)
    mesh.update()


def set_corner_uv(mesh: bpy.types.Mesh, corner_uv: np.ndarray, layer: str = "UVMap") -> None:
    """Write (m*3,2) per-triangle-corner UVs (the order of :func:`arrays_from_mesh`) into the named
    UV layer (created if missing) and make it the active and rendered one. The mesh must be
    triangles: a fanned n-gon's shared corners could not hold two UVs."""
    uv_layer = mesh.uv_layers.get(layer) or mesh.uv_layers.new(name=layer)
    loops = _fan_loops(mesh).ravel()
    if len(loops) != len(mesh.loops) or len(corner_uv) != len(loops):
        raise ValueError(f"mesh {mesh.name!r}: {len(corner_uv)} corner UVs for {len(mesh.loops)} corners "
                         "(triangulate the mesh first)")
    uv = np.empty((len(mesh.loops), 2), np.float32)
    uv[loops] = np.asarray(corner_uv, np.float32).reshape(-1, 2)
    uv_layer.data.foreach_set("uv", uv.ravel())
    mesh.uv_layers.active = uv_layer
    uv_layer.active_render = True
