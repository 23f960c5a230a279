"""Mesh objects: PLY files through Blender's native importer (fast, keeps vertex colours as a colour
attribute), and textured meshes from arrays."""
from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from ..errors import ReconstructionError
from . import materials
from .mesh_arrays import mesh_from_arrays


def import_ply_mesh(context: bpy.types.Context, path: Path, name: str, scale: float,
                    collection: bpy.types.Collection) -> bpy.types.Object:
    """Import `path` (checked beforehand) as one object in `collection`; data stays in file units (mm),
    the object's scale converts. Vertex colours get an unlit material."""
    before = set(bpy.data.objects)
    # forward Y / up Z is the identity: the file's axes are kept, the import's root empty turns them.
    result = bpy.ops.wm.ply_import(filepath=str(path), forward_axis='Y', up_axis='Z', global_scale=1.0,
                                   import_colors='SRGB', merge_verts=False)
    created = [o for o in bpy.data.objects if o not in before]
    if 'FINISHED' not in result or len(created) != 1:
        raise ReconstructionError(path, f"Blender's PLY importer did not create one object ({result}, "
                                  f"{len(created)} objects)")
    obj = created[0]
    for users in list(obj.users_collection):
        users.objects.unlink(obj)
    collection.objects.link(obj)
    obj.name = obj.data.name = name
    obj.scale = (scale, scale, scale)
    colours = obj.data.color_attributes
    if len(colours):
        obj.data.materials.append(materials.attribute_colour_material(f"{name} colour", colours[0].name))
    return obj


def textured_object(name: str, vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray,
                    image: bpy.types.Image, *, collection: bpy.types.Collection | None = None,
                    matrix_world=None) -> bpy.types.Object:
    """A new mesh object (vertices (n,3), faces (m,3), corner_uv (m*3,2)) with the unlit material,
    smooth-shaded, linked to ``collection`` (default: the scene's)."""
    mesh = mesh_from_arrays(name, vertices, faces, corner_uv=corner_uv)
    mesh.polygons.foreach_set("use_smooth", np.ones(len(mesh.polygons), dtype=bool))
    mesh.materials.append(materials.unlit_material(f"{name}_unlit", image))
    obj = bpy.data.objects.new(name, mesh)
    (collection or bpy.context.scene.collection).objects.link(obj)
    if matrix_world is not None:
        obj.matrix_world = matrix_world
    return obj
