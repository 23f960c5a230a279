"""Unlit materials for photogrammetry colour: the colour already carries the capture's lighting."""
from __future__ import annotations

import bpy


def _unlit(name: str) -> tuple[bpy.types.Material, bpy.types.NodeTree]:
    material = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):  # from 5.0 every material has a node tree (use_nodes is deprecated)
        material.use_nodes = True
    tree = material.node_tree
    tree.nodes.clear()
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    emission = tree.nodes.new("ShaderNodeEmission")
    tree.links.new(emission.outputs["Emission"], output.inputs["Surface"])
    return material, tree


def attribute_colour_material(name: str, attribute: str) -> bpy.types.Material:
    """Emission from a geometry colour attribute (vertex colours of a mesh, point colours of a cloud)."""
    material, tree = _unlit(name)
    node = tree.nodes.new("ShaderNodeAttribute")
    node.attribute_type = 'GEOMETRY'
    node.attribute_name = attribute
    tree.links.new(node.outputs["Color"], tree.nodes["Emission"].inputs["Color"])
    return material


def image_material(name: str, image: bpy.types.Image) -> bpy.types.Material:
    """Emission from an image through the mesh's UV map (image planes)."""
    material, tree = _unlit(name)
    node = tree.nodes.new("ShaderNodeTexImage")
    node.image = image
    tree.links.new(node.outputs["Color"], tree.nodes["Emission"].inputs["Color"])
    return material
