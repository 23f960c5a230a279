"""Unlit materials for photogrammetry colour: the colour already carries the capture's lighting.

- :func:`attribute_colour_material`: a colour attribute (vertex colours, point colours) as emission.
- :func:`image_material`: an image through the UV map as emission (image planes).
- :func:`unlit_material`: the baked texture, for rendering and export. An Image Texture feeds an
  Emission shader (strength 1) for camera rays and a Transparent BSDF for every other ray (the
  "light path trick"): Cycles renders the texture's colour unchanged without lighting anything
  else, and Blender's glTF exporter recognises the pattern and writes ``KHR_materials_unlit``,
  the glTF way to ship photogrammetry colour.
"""
from __future__ import annotations

import bpy


def _new_material(name: str) -> bpy.types.Material:
    """A material with an empty node tree."""
    material = bpy.data.materials.new(name)
    if material.node_tree is None:  # Blender < 5 creates materials without nodes (use_nodes is deprecated in 5)
        material.use_nodes = True
    material.node_tree.nodes.clear()
    return material


def _emission(name: str) -> tuple[bpy.types.Material, bpy.types.NodeTree]:
    material = _new_material(name)
    tree = material.node_tree
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    emission = tree.nodes.new("ShaderNodeEmission")
    tree.links.new(emission.outputs["Emission"], output.inputs["Surface"])
    return material, tree


def attribute_colour_material(name: str, attribute: str) -> bpy.types.Material:
    """Emission from a geometry colour attribute (vertex colours of a mesh, point colours of a cloud)."""
    material, tree = _emission(name)
    node = tree.nodes.new("ShaderNodeAttribute")
    node.attribute_type = 'GEOMETRY'
    node.attribute_name = attribute
    tree.links.new(node.outputs["Color"], tree.nodes["Emission"].inputs["Color"])
    return material


def image_material(name: str, image: bpy.types.Image) -> bpy.types.Material:
    """Emission from an image through the mesh's UV map (image planes)."""
    material, tree = _emission(name)
    node = tree.nodes.new("ShaderNodeTexImage")
    node.image = image
    tree.links.new(node.outputs["Color"], tree.nodes["Emission"].inputs["Color"])
    return material


def unlit_material(name: str, image: bpy.types.Image) -> bpy.types.Material:
    """Image Texture -> Emission; Mix Shader(Is Camera Ray: Transparent | Emission) -> Output."""
    mat = _new_material(name)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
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
