"""Blender mesh objects through the numpy geometry functions: arrays out, one call, write back.

The geometry works in millimetres. A mesh's coordinates are in the object's local units, and
what a local unit measures follows from the object's world scale and the scene's unit scale
(one Blender unit = ``scale_length`` metres): :func:`mm_per_unit_of`. The importer keeps the
bridge's millimetres in the mesh with object scale 0.001, so its meshes have 1 mm per local
unit; a mesh modelled in metres at scale 1 has 1000. Each wrapper takes ``mm_per_unit``
explicitly or derives it from the object. The object must be in Object Mode, where its mesh
data is current.
"""
from __future__ import annotations

import bpy
import numpy as np

from ..geometry import (CleanupOptions, CleanupReport, HoleOptions, HoleReport, SmoothReport, clean_mesh,
                        fill_holes, smooth)
from ..errors import SceneError
from ..geometry.cleanup import source_vertices
from ..geometry.fairing import harmonic_fill
from .mesh_arrays import arrays_from_mesh, replace_geometry

MM_PER_METRE = 1000.0
_UNIFORM = 1e-5  # relative spread of the three axis scales still treated as one scale


def mm_per_unit_of(obj: bpy.types.Object, scene: bpy.types.Scene | None = None) -> float:
    """Millimetres per local coordinate unit of `obj`: world scale x scene unit scale x 1000.

    Raises SceneError for a non-uniform scale (mm thresholds then mean different things along
    different axes; apply the scale first)."""
    scene = scene or bpy.context.scene
    bpy.context.view_layer.update()  # matrix_world is stale right after a script sets a scale
    scale = np.abs(np.array(obj.matrix_world.to_scale()))
    if scale.min() <= 0 or scale.max() - scale.min() > _UNIFORM * scale.max():
        raise SceneError(f"object {obj.name!r} has a non-uniform scale {tuple(np.round(scale, 6))}; apply its "
                         "scale (Object > Apply > Scale) so lengths in mm mean the same along every axis")
    # object scales are float32: 0.001 is 0.0010000000475; keep the digits that carry meaning
    return float(f"{scale.mean() * scene.unit_settings.scale_length * MM_PER_METRE:.7g}")


def _mesh_of(obj: bpy.types.Object) -> bpy.types.Mesh:
    if obj is None or obj.type != "MESH":
        raise SceneError(f"object {getattr(obj, 'name', None)!r} is not a mesh object")
    if obj.mode == "EDIT":
        raise SceneError(f"object {obj.name!r} is in Edit Mode; switch to Object Mode first")
    return obj.data


def mm_arrays(obj: bpy.types.Object, mm_per_unit: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """(vertices in mm, triangles, mm per unit) of a mesh object; n-gons are fanned."""
    mesh = _mesh_of(obj)
    scale = mm_per_unit_of(obj) if mm_per_unit is None else float(mm_per_unit)
    vertices, faces = arrays_from_mesh(mesh)
    return vertices * scale, faces, scale


def _point_colour_layers(mesh: bpy.types.Mesh):
    return [a for a in mesh.color_attributes if a.domain == 'POINT']


def _append_geometry(mesh: bpy.types.Mesh, vertices: np.ndarray, new_faces: np.ndarray) -> None:
    """Add vertices beyond the mesh's own and triangles after its polygons, leaving existing
    polygons (and their UVs and attributes) untouched. Per-vertex colours of the new vertices are
    interpolated from the hole's rim (harmonic over the new triangles) instead of the attribute
    default, black."""
    n_old, p_old, l_old = len(mesh.vertices), len(mesh.polygons), len(mesh.loops)
    colours = []
    for layer in _point_colour_layers(mesh):
        values = np.empty(n_old * 4, np.float32)
        layer.data.foreach_get("color", values)
        colours.append((layer.name, values.reshape(-1, 4)))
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
    new_vertices = np.arange(n_old, len(vertices))
    for name, values in colours:
        grown = np.vstack([values, np.zeros((len(vertices) - n_old, 4), np.float32)])
        filled = harmonic_fill(grown, new_faces, new_vertices)
        mesh.color_attributes[name].data.foreach_set("color", np.ascontiguousarray(filled, np.float32).ravel())


def apply_filled(obj: bpy.types.Object, n_faces: int, out_vertices_mm: np.ndarray, out_faces: np.ndarray,
                 scale: float) -> None:
    """Write fill_holes' result back: the triangles after the first ``n_faces`` are appended."""
    if len(out_faces) > n_faces:
        _append_geometry(_mesh_of(obj), out_vertices_mm / scale, out_faces[n_faces:])


def fill_holes_object(obj: bpy.types.Object, options: HoleOptions | None = None,
                      mm_per_unit: float | None = None, progress=None) -> HoleReport:
    """Fill the holes of a mesh object (its outer border stays open); new triangles are appended."""
    vertices, faces, scale = mm_arrays(obj, mm_per_unit)
    out_v, out_f, report = fill_holes(vertices, faces, options, progress=progress)
    apply_filled(obj, len(faces), out_v, out_f, scale)
    return report


def clean_object(obj: bpy.types.Object, options: CleanupOptions | None = None,
                 mm_per_unit: float | None = None) -> CleanupReport:
    """Repair a mesh object's topology; its geometry is replaced by triangles. Per-vertex colours
    are carried over (per-corner data such as UVs is not: cleanup comes before unwrapping)."""
    vertices, faces, scale = mm_arrays(obj, mm_per_unit)
    mesh = obj.data
    colours = []
    for layer in _point_colour_layers(mesh):
        values = np.empty(len(mesh.vertices) * 4, np.float32)
        layer.data.foreach_get("color", values)
        colours.append((layer.name, layer.data_type, values.reshape(-1, 4)))
    out_v, out_f, report = clean_mesh(vertices, faces, options)
    replace_geometry(mesh, out_v / scale, out_f)
    if colours:
        source = source_vertices(vertices, out_v)
        for name, data_type, values in colours:
            layer = mesh.color_attributes.get(name) or mesh.color_attributes.new(name, data_type, 'POINT')
            layer.data.foreach_set("color", np.ascontiguousarray(values[source]).ravel())
    return report


def smooth_object(obj: bpy.types.Object, preset: int | None = None, method: str | None = None,
                  iterations: int | None = None, mm_per_unit: float | None = None, **options) -> SmoothReport:
    """Smooth a mesh object in place (only vertex positions change)."""
    vertices, faces, scale = mm_arrays(obj, mm_per_unit)
    out_v, report = smooth(vertices, faces, preset=preset, method=method, iterations=iterations, **options)
    obj.data.vertices.foreach_set("co", np.ascontiguousarray(out_v / scale, np.float32).ravel())
    obj.data.update()
    return report
