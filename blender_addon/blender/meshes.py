"""Meshes through Blender's native PLY importer (fast, keeps vertex colours as a colour attribute)."""
from __future__ import annotations

from pathlib import Path

import bpy

from . import materials
from ..errors import ReconstructionError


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
