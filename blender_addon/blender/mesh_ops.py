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


_VALUES = {"FLOAT": "value", "INT": "value", "INT8": "value", "BOOLEAN": "value", "FLOAT2": "vector",
           "FLOAT_VECTOR": "vector", "FLOAT_COLOR": "color", "BYTE_COLOR": "color"}


def _user_attributes(mesh: bpy.types.Mesh, domain: str):
    """(name, values (count, width)) of the mesh's own attributes on a domain (internal ones,
    named with a leading dot, are Blender's bookkeeping and rebuilt by it)."""
    out = []
    for attr in mesh.attributes:
        if attr.domain != domain or attr.name.startswith(".") or attr.data_type not in _VALUES:
            continue
        count = len(attr.data)
        width = {"FLOAT2": 2, "FLOAT_VECTOR": 3, "FLOAT_COLOR": 4, "BYTE_COLOR": 4}.get(attr.data_type, 1)
        dtype = bool if attr.data_type == "BOOLEAN" else (np.int32 if "INT" in attr.data_type else np.float32)
        values = np.empty(count * width, dtype)
        attr.data.foreach_get(_VALUES[attr.data_type], values)
        out.append((attr.name, values.reshape(count, width)))
    return out


def _set_attribute(mesh: bpy.types.Mesh, name: str, values: np.ndarray) -> None:
    attr = mesh.attributes[name]
    kind = attr.data_type
    values = values.astype(bool if kind == "BOOLEAN" else (np.int32 if "INT" in kind else np.float32))
    attr.data.foreach_set(_VALUES[kind], np.ascontiguousarray(values).ravel())


def _corner_sources(faces_out: np.ndarray, source: np.ndarray, old_corners: np.ndarray, rim):
    """For the rim-edited faces: per corner, the two original corners (3 * face + k) it takes its
    values from and the weight of the second (split vertices lie between two corners, a merged
    corner keeps the mover's values, every other corner is its own)."""
    n = rim.n_vertices
    orig = old_corners.reshape(-1, 3)[source]  # (f, 3) vertices of each face's original
    mapped = orig.copy()
    if len(rim.merged):
        to = np.arange(n)
        to[rim.merged[:, 0]] = rim.merged[:, 1]
        mapped = to[orig]
    base = 3 * source[:, None]
    first = np.zeros(faces_out.shape, np.int64)
    second = np.zeros(faces_out.shape, np.int64)
    weight = np.zeros(faces_out.shape)
    split = faces_out >= n
    for k in range(3):
        x = faces_out[:, k]
        match = np.argmax(mapped == x[:, None], axis=1)
        first[:, k] = second[:, k] = base[:, 0] + match
        s = split[:, k]
        if s.any():
            i = x[s] - n
            a, b = rim.split_edges[i, 0], rim.split_edges[i, 1]
            first[s, k] = base[s, 0] + np.argmax(mapped[s] == a[:, None], axis=1)
            second[s, k] = base[s, 0] + np.argmax(mapped[s] == b[:, None], axis=1)
            weight[s, k] = rim.split_t[i]
    return first.ravel(), second.ravel(), weight.ravel()


def _write_fill(mesh: bpy.types.Mesh, vertices: np.ndarray, faces_out: np.ndarray, n_faces: int, rim) -> None:
    """Write fill_holes' result into the mesh, keeping its polygons' attributes (UVs, corner and
    face data). Without rim edits the new triangles are appended after the polygons; with them
    (triangle meshes only: see :func:`fill_holes_object`) edited polygons are rewritten in
    place, their values interpolated on split edges, pieces of split faces follow with their
    face's values, then the new triangles, and the faces and vertices merges and trims left unused go.
    Per-vertex colours of new vertices come from the hole's rim (harmonic over the new
    triangles; split vertices between their edge's ends) instead of the attribute default, black."""
    n_old, p_old, l_old = len(mesh.vertices), len(mesh.polygons), len(mesh.loops)
    edited = rim is not None and rim.edited
    colours = _user_attributes(mesh, 'POINT')
    colours = [(name, values) for name, values in colours if mesh.attributes[name].data_type.endswith("COLOR")]
    corners = np.empty(l_old, np.int32)
    mesh.loops.foreach_get("vertex_index", corners)
    starts = np.empty(p_old, np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    if edited:
        n_edited = p_old - len(rim.removed_faces) + len(rim.piece_of)
        source = rim.face_source()
        keep = np.setdiff1d(np.arange(p_old), rim.removed_faces)
        corner_attrs, face_attrs = _user_attributes(mesh, 'CORNER'), _user_attributes(mesh, 'FACE')
        first, second, weight = _corner_sources(faces_out[:n_edited], source, corners, rim)
        # the removed polygons keep their slots until the end: rows of the final polygon list
        slot = np.concatenate([keep, p_old + np.arange(len(faces_out) - (p_old - len(rim.removed_faces)))])
        appended = faces_out[p_old - len(rim.removed_faces):]
        corners = corners.copy()
        corners.reshape(-1, 3)[keep] = faces_out[:len(keep)]
    else:
        appended = faces_out[n_faces:]
    mesh.vertices.add(len(vertices) - n_old)
    mesh.vertices.foreach_set("co", np.ascontiguousarray(vertices, np.float32).ravel())
    mesh.loops.add(appended.size)
    mesh.loops.foreach_set("vertex_index", np.concatenate([corners, appended.ravel().astype(np.int32)]))
    mesh.polygons.add(len(appended))
    new_starts = l_old + np.arange(0, appended.size, 3, dtype=np.int32)
    mesh.polygons.foreach_set("loop_start", np.concatenate([starts, new_starts]))
    mesh.update(calc_edges=True)
    mesh.validate(clean_customdata=False)
    if edited:
        corner_slot = (3 * slot[:n_edited, None] + np.arange(3)).ravel()
        for name, values in corner_attrs:
            grown = np.zeros((len(mesh.loops), values.shape[1]), values.dtype)
            grown[:l_old] = values
            mixed = values[first] * (1 - weight[:, None]) + values[second] * weight[:, None]
            grown[corner_slot] = mixed if values.dtype.kind == "f" else values[np.where(weight < 0.5, first, second)]
            _set_attribute(mesh, name, grown)
        for name, values in face_attrs:
            grown = np.zeros((len(mesh.polygons), values.shape[1]), values.dtype)
            grown[:p_old] = values
            grown[slot[:n_edited]] = values[source]
            _set_attribute(mesh, name, grown)
    new_vertices = np.arange(n_old, len(vertices))
    for name, values in colours:
        grown = np.vstack([values, np.zeros((len(vertices) - n_old, 4), np.float32)])
        if edited and len(rim.split_t):
            at = n_old + np.arange(len(rim.split_t))
            t = rim.split_t[:, None]
            grown[at] = (1 - t) * values[rim.split_edges[:, 0]] + t * values[rim.split_edges[:, 1]]
            new_vertices = new_vertices[len(rim.split_t):]
        filled = harmonic_fill(grown, faces_out[n_faces if not edited else n_edited:], new_vertices)
        mesh.attributes[name].data.foreach_set("color", np.ascontiguousarray(filled, np.float32).ravel())
    if edited:
        _drop(mesh, rim.removed_faces, rim.unused_vertices)


def _drop(mesh: bpy.types.Mesh, polygons, vertices) -> None:
    """Remove polygons and (then unused) vertices; the others keep their order."""
    import bmesh

    bm = bmesh.new()
    bm.from_mesh(mesh)
    bm.faces.ensure_lookup_table()
    bm.verts.ensure_lookup_table()
    bmesh.ops.delete(bm, geom=[bm.faces[int(i)] for i in polygons], context='FACES_ONLY')
    bmesh.ops.delete(bm, geom=[bm.verts[int(i)] for i in vertices], context='VERTS')
    bm.to_mesh(mesh)
    bm.free()
    mesh.update()


def apply_filled(obj: bpy.types.Object, n_faces: int, out_vertices_mm: np.ndarray, out_faces: np.ndarray,
                 scale: float, rim=None) -> None:
    """Write fill_holes' result back (see :func:`_write_fill`)."""
    if len(out_faces) > n_faces or (rim is not None and rim.edited):
        _write_fill(_mesh_of(obj), out_vertices_mm / scale, out_faces, n_faces, rim)


def editable_faces(obj: bpy.types.Object) -> np.ndarray:
    """Which triangles of :func:`mm_arrays` the rim edits may change: all when every polygon is a
    triangle (triangle i is polygon i), none otherwise (n-gons are fanned, and rewriting one
    fan triangle would change the polygon)."""
    sizes = np.empty(len(obj.data.polygons), np.int32)
    obj.data.polygons.foreach_get("loop_total", sizes)
    return np.full(int(np.maximum(sizes - 2, 0).sum()), bool((sizes == 3).all()))


def fill_holes_object(obj: bpy.types.Object, options: HoleOptions | None = None,
                      mm_per_unit: float | None = None, progress=None) -> HoleReport:
    """Fill the holes of a mesh object (its outer border stays open). New triangles are appended;
    polygons along a rim may be split or merged where the rim needs it (the surface stays, their
    UVs and attributes are interpolated; ``report.rim`` lists them), vertices merges leave unused
    are removed."""
    vertices, faces, scale = mm_arrays(obj, mm_per_unit)
    out_v, out_f, report = fill_holes(vertices, faces, options, progress=progress, editable_faces=editable_faces(obj))
    apply_filled(obj, len(faces), out_v, out_f, scale, report.rim)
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
