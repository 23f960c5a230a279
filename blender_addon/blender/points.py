"""Fused point clouds: a mesh of vertices with a colour attribute, shown as Cycles-renderable points
by a Geometry Nodes modifier (Mesh to Points, Set Material)."""
from __future__ import annotations

import bpy
import numpy as np

from . import materials
from .mesh_arrays import mesh_from_arrays

COLOUR_ATTRIBUTE = "Col"
NODE_GROUP = "COLMAP point display"


def srgb_to_linear(rgb8: np.ndarray) -> np.ndarray:
    """(n,3) uint8 sRGB -> (n,3) float32 linear (Blender's float colour attributes are linear)."""
    c = np.asarray(rgb8, np.float32) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def point_display_group(material: bpy.types.Material) -> bpy.types.NodeTree:
    """Geometry Nodes: mesh vertices -> points of a given radius with `material`."""
    group = bpy.data.node_groups.new(NODE_GROUP, "GeometryNodeTree")
    group.interface.new_socket("Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
    radius = group.interface.new_socket("Radius", in_out='INPUT', socket_type='NodeSocketFloat')
    radius.default_value, radius.min_value = 0.5, 0.0
    group.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
    nodes, links = group.nodes, group.links
    source, sink = nodes.new("NodeGroupInput"), nodes.new("NodeGroupOutput")
    to_points = nodes.new("GeometryNodeMeshToPoints")
    set_material = nodes.new("GeometryNodeSetMaterial")
    set_material.inputs["Material"].default_value = material
    links.new(source.outputs["Geometry"], to_points.inputs["Mesh"])
    links.new(source.outputs["Radius"], to_points.inputs["Radius"])
    links.new(to_points.outputs["Points"], set_material.inputs["Geometry"])
    links.new(set_material.outputs["Geometry"], sink.inputs["Geometry"])
    return group


def make_points(name: str, xyz: np.ndarray, rgb8: np.ndarray | None, radius: float, scale: float,
                collection: bpy.types.Collection) -> bpy.types.Object:
    """A point-cloud object: vertices in model units (mm), object scale `scale`, point radius in model units."""
    colours = None if rgb8 is None else srgb_to_linear(rgb8)
    mesh = mesh_from_arrays(name, xyz, vertex_colors=colours, color_name=COLOUR_ATTRIBUTE)
    obj = bpy.data.objects.new(name, mesh)
    obj.scale = (scale, scale, scale)
    material = materials.attribute_colour_material(f"{name} colour", COLOUR_ATTRIBUTE)
    group = point_display_group(material)
    modifier = obj.modifiers.new("Point display", 'NODES')
    modifier.node_group = group
    modifier[group.interface.items_tree["Radius"].identifier] = float(radius)
    collection.objects.link(obj)
    return obj
