"""Undistorted photos as camera backgrounds and, optionally, as planes in front of the cameras."""
from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from ..io import camera_math
from ..io.colmap_model import CameraView
from . import materials
from .mesh_arrays import mesh_from_arrays


def load_image(path: Path) -> bpy.types.Image:
    image = bpy.data.images.load(str(path), check_existing=True)
    image.colorspace_settings.name = "sRGB"
    return image


def add_background(camera: bpy.types.Object, image: bpy.types.Image, alpha: float = 1.0) -> None:
    """Show the photo behind the camera view, stretched to the frame (the frame is the image's own size)."""
    data = camera.data
    background = data.background_images.new()
    background.image = image
    background.frame_method = 'STRETCH'
    background.alpha = alpha
    data.show_background_images = True


def make_image_plane(view: CameraView, camera: bpy.types.Object, image: bpy.types.Image, depth: float,
                     scale: float, collection: bpy.types.Collection) -> bpy.types.Object:
    """A quad exactly filling the camera's view at `depth` (model units), parented to the camera."""
    corners = camera_math.image_plane_corners(view.width, view.height, view.fx, view.fy, view.cx, view.cy, depth)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    mesh = mesh_from_arrays(f"{camera.name} image", corners * scale, faces, corner_uv=uv[faces.ravel()])
    mesh.materials.append(materials.image_material(f"{camera.name} image", image))
    obj = bpy.data.objects.new(f"{camera.name} image", mesh)
    obj.parent = camera
    collection.objects.link(obj)
    return obj
