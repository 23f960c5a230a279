"""A textured mesh object whose material shows the baked photo colour as is (unlit).

The material is an Image Texture feeding an Emission shader (strength 1) for camera rays and a
Transparent BSDF for every other ray (the "light path trick"): Cycles renders the texture's
colour unchanged without lighting anything else, and Blender's glTF exporter recognises the
pattern and writes ``KHR_materials_unlit``, the glTF way to ship photogrammetry colour.
"""
from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from .mesh_arrays import mesh_from_arrays


def load_image(path: str | Path, *, linear: bool | None = None) -> bpy.types.Image:
    """Load a texture file; EXR (or ``linear=True``) is tagged linear, anything else sRGB."""
    path = Path(path)
    image = bpy.data.images.load(str(path), check_existing=False)
    is_linear = path.suffix.lower() == ".exr" if linear is None else linear
    image.colorspace_settings.name = "Linear Rec.709" if is_linear else "sRGB"
    return image


def image_from_array(name: str, linear: np.ndarray) -> bpy.types.Image:
    """A float image datablock from an (H,W,3|4) linear array with row 0 at the top."""
    a = np.asarray(linear, np.float32)
    h, w = a.shape[:2]
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., : a.shape[2]] = a
    image = bpy.data.images.new(name, w, h, alpha=False, float_buffer=True)
    image.colorspace_settings.name = "Linear Rec.709"
    image.pixels.foreach_set(rgba[::-1].ravel())  # Blender stores rows bottom-up
    image.pack()
    return image


def unlit_material(name: str, image: bpy.types.Image) -> bpy.types.Material:
    """Image Texture -> Emission; Mix Shader(Is Camera Ray: Transparent | Emission) -> Output."""
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender < 5 creates materials without nodes
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    mix = nodes.new("ShaderNodeMixShader")
    path = nodes.new("ShaderNodeLightPath")
    clear = nodes.new("ShaderNodeBsdfTransparent")
    emit = nodes.new("ShaderNodeEmission")
    emit.inputs["Strength"].default_value = 1.0
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.interpolation = "Linear"
    tex.extension = "EXTEND"
    links.new(tex.outputs["Color"], emit.inputs["Color"])
    links.new(path.outputs["Is Camera Ray"], mix.inputs[0])
    links.new(clear.outputs[0], mix.inputs[1])
    links.new(emit.outputs["Emission"], mix.inputs[2])
    links.new(mix.outputs["Shader"], out.inputs["Surface"])
    for node, x, y in ((out, 500, 0), (mix, 300, 0), (path, 50, 250), (clear, 50, 80), (emit, 50, -80), (tex, -300, -80)):
        node.location = (x, y)
    return mat


def textured_object(name: str, vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray,
                    image: bpy.types.Image, *, collection: bpy.types.Collection | None = None,
                    matrix_world=None) -> bpy.types.Object:
    """A new mesh object (vertices (n,3), faces (m,3), corner_uv (m*3,2)) with the unlit material,
    smooth-shaded, linked to ``collection`` (default: the scene's)."""
    mesh = mesh_from_arrays(name, vertices, faces, corner_uv=corner_uv)
    mesh.polygons.foreach_set("use_smooth", np.ones(len(mesh.polygons), dtype=bool))
    mesh.materials.append(unlit_material(f"{name}_unlit", image))
    obj = bpy.data.objects.new(name, mesh)
    (collection or bpy.context.scene.collection).objects.link(obj)
    if matrix_world is not None:
        obj.matrix_world = matrix_world
    return obj
