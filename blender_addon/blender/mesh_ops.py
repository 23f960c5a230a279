"""Blender mesh objects through the numpy geometry functions: arrays out, one call, write back.

The geometry works in millimetres; mesh coordinates are in the object's local units, so each
wrapper takes ``mm_per_unit`` (1000 for meshes imported with the add-on's default scale of
0.001, i.e. stored in metres; 1 for meshes kept in millimetres). The object must be in Object
Mode, where its mesh data is current.
"""
from __future__ import annotations

import bpy
import numpy as np

from ..geometry import (CleanupOptions, CleanupReport, HoleOptions, HoleReport, SmoothReport, clean_mesh,
                        fill_holes, smooth)
from .mesh_arrays import arrays_from_mesh, replace_geometry

MM_PER_METRE = 1000.0


def _mesh_of(obj: bpy.types.Object) -> bpy.types.Mesh:
    if obj is None or obj.type != "MESH":
        raise ValueError(f"object {getattr(obj, 'name', None)!r} is not a mesh object")
    if obj.mode == "EDIT":
        raise ValueError(f"object {obj.name!r} is in Edit Mode; switch to Object Mode first")
    return obj.data


def _append_geometry(mesh: bpy.types.Mesh, vertices: np.ndarray, new_faces: np.ndarray) -> None:
    """Add vertices beyond the mesh's own and triangles after its polygons, leaving existing
    polygons (and their UVs and attributes) untouched."""
    n_old, p_old, l_old = len(mesh.vertices), len(mesh.polygons), len(mesh.loops)
    corners = np.empty(l_old, np.int32)
    mesh.loops.foreach_get("vertex_index", corners)
    starts = np.empty(p_old, np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    mesh.vertices.add(len(vertices) - n_old)
    mesh.vertices.foreach_set("co", np.ascontiguousarray(vertices, np.float32).ravel())
    mesh.loops.add(new_faces.size)
    mesh.loops.foreach_set("vertex_index", np.concatenate([corners, new_faces.ravel().astype(np.int32)]))
    mesh.polygons.add(len(new_faces))
    new_starts = l_old + np.arange(0, new_faces.size, 3, dtype=np.int32)
    mesh.polygons.foreach_set("loop_start", np.concatenate([starts, new_starts]))
    mesh.update(calc_edges=True)
    mesh.validate(clean_customdata=False)


def _mm_arrays(obj: bpy.types.Object, mm_per_unit: float):
    """(mesh, vertices in mm, triangles) of a mesh object."""
    mesh = _mesh_of(obj)
    vertices, faces = arrays_from_mesh(mesh)
    return mesh, vertices * mm_per_unit, faces


def fill_holes_object(obj: bpy.types.Object, options: HoleOptions | None = None,
                      mm_per_unit: float = MM_PER_METRE, progress=None) -> HoleReport:
    """Fill the holes of a mesh object (its outer border stays open); new triangles are appended."""
    mesh, vertices, faces = _mm_arrays(obj, mm_per_unit)
    out_v, out_f, report = fill_holes(vertices, faces, options, progress=progress)
    if len(out_f) > len(faces):
        _append_geometry(mesh, out_v / mm_per_unit, out_f[len(faces):])
    return report


def clean_object(obj: bpy.types.Object, options: CleanupOptions | None = None,
                 mm_per_unit: float = MM_PER_METRE) -> CleanupReport:
    """Repair a mesh object's topology; its geometry is replaced by triangles."""
    mesh, vertices, faces = _mm_arrays(obj, mm_per_unit)
    out_v, out_f, report = clean_mesh(vertices, faces, options)
    replace_geometry(mesh, out_v / mm_per_unit, out_f)
    return report


def smooth_object(obj: bpy.types.Object, preset: int | None = None, method: str | None = None,
                  iterations: int | None = None, mm_per_unit: float = MM_PER_METRE, **options) -> SmoothReport:
    """Smooth a mesh object in place (only vertex positions change)."""
    mesh, vertices, faces = _mm_arrays(obj, mm_per_unit)
    out_v, report = smooth(vertices, faces, preset=preset, method=method, iterations=iterations, **options)
    mesh.vertices.foreach_set("co", np.ascontiguousarray(out_v / mm_per_unit, np.float32).ravel())
    mesh.update()
    return report
