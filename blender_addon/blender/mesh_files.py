"""Meshes in and out of files for the headless mesh steps: a .blend, or a PLY in the bridge's
millimetres (read with Blender's importer as the add-on imports meshes: mm data at object scale
0.001; written back in mm and the file's axes)."""
from __future__ import annotations

from pathlib import Path

import bpy
from mathutils import Matrix

from ..export.atomic import write_atomically
from . import meshes

DEFAULT_SCALE = 0.001  # the importer's default: the file's mm shown as metres


def load_ply_scene(context: bpy.types.Context, path: Path) -> bpy.types.Object:
    """The (checked) PLY mesh as the only object of the current (emptied) scene."""
    return meshes.import_ply_mesh(context, path, path.stem, DEFAULT_SCALE, context.scene.collection)


def export_ply(context: bpy.types.Context, obj: bpy.types.Object, path: Path, mm_per_unit: float) -> Path:
    """Write `obj`'s mesh to `path` atomically in millimetres, in its own (local) axes, with its
    normals and vertex colours (Blender's exporter: float32 positions; a .ply read into a step keeps
    its own layout only on the direct .ply -> .ply path of the CLI). The object's transform is
    restored afterwards."""
    kept_basis, kept_selection = obj.matrix_basis.copy(), obj.select_get()
    others = [o for o in context.view_layer.objects if o.select_get() and o is not obj]
    try:
        for other in others:
            other.select_set(False)
        obj.select_set(True)
        obj.matrix_world = Matrix.Scale(mm_per_unit, 4)  # local units -> mm, no rotation
        context.view_layer.update()

        def write(temporary: Path) -> None:
            result = bpy.ops.wm.ply_export(filepath=str(temporary), check_existing=False, export_selected_objects=True,
                                           apply_modifiers=False, export_uv=False, export_normals=True,
                                           export_attributes=False, export_colors='SRGB', ascii_format=False,
                                           forward_axis='Y', up_axis='Z', global_scale=1.0)
            if 'FINISHED' not in result:
                raise OSError(f"{path}: Blender's PLY exporter returned {result}")

        return write_atomically(path, write)
    finally:
        obj.matrix_basis = kept_basis
        obj.select_set(kept_selection)
        for other in others:
            other.select_set(True)
        context.view_layer.update()
