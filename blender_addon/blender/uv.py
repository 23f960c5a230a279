"""UV atlas by Blender's Smart UV Project (C code: about a second for 200k triangles, where
xatlas takes minutes on a loaded machine); the result is an ordinary :class:`Atlas`."""
from __future__ import annotations

import math

import bpy
import numpy as np

from ..texturing.atlas import Atlas, AtlasOptions, atlas_from_corner_uv
from .mesh_arrays import corner_uv_from_mesh, mesh_from_arrays


def smart_uv_atlas(vertices: np.ndarray, faces: np.ndarray, options: AtlasOptions = AtlasOptions(), *,
                   angle_limit_deg: float = 66.0) -> Atlas:
    """Charts split where normals turn by more than ``angle_limit_deg``, packed with
    ``options.padding`` texels between them at ``options.resolution``; triangles keep their order."""
    mesh = mesh_from_arrays("__uv_atlas__", vertices, faces)
    mesh.uv_layers.new(name="UVMap")
    obj = bpy.data.objects.new("__uv_atlas__", mesh)
    scene = bpy.context.scene
    scene.collection.objects.link(obj)
    view_layer = bpy.context.view_layer
    active, selected = view_layer.objects.active, [o for o in view_layer.objects if o.select_get()]
    try:
        if active is not None and active.mode != "OBJECT":
            bpy.ops.object.mode_set(mode="OBJECT")
        for o in selected:
            o.select_set(False)
        obj.select_set(True)
        view_layer.objects.active = obj
        bpy.ops.object.mode_set(mode="EDIT")
        bpy.ops.mesh.select_all(action="SELECT")
        result = bpy.ops.uv.smart_project(angle_limit=math.radians(angle_limit_deg),
                                          island_margin=options.padding / options.resolution,
                                          area_weight=0.0, correct_aspect=True, scale_to_bounds=False)
        bpy.ops.object.mode_set(mode="OBJECT")
        if "FINISHED" not in result:
            raise RuntimeError(f"Smart UV Project failed: {result}")
        corner_uv = corner_uv_from_mesh(mesh)
    finally:
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)
        for o in selected:
            if o.name in view_layer.objects:
                o.select_set(True)
        view_layer.objects.active = active
    return atlas_from_corner_uv(faces, corner_uv, options.resolution)
