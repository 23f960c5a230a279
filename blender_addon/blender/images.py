"""Images in Blender: texture files as image datablocks, undistorted photos as camera
backgrounds and, optionally, as planes in front of the cameras."""
from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from ..io import camera_math
from ..io.colmap_model import CameraView
from . import materials
from .mesh_arrays import mesh_from_arrays


def load_image(path: str | Path, *, linear: bool | None = None, reuse: bool = False) -> bpy.types.Image:
    """Load an image file; EXR (or ``linear=True``) is tagged linear, anything else sRGB. ``reuse``:
    the datablock of the same file if one is loaded already (photos shared by cameras)."""
    path = Path(path)
    image = bpy.data.images.load(str(path), check_existing=reuse)
    is_linear = path.suffix.lower() == ".exr" if linear is None else linear
    image.colorspace_settings.name = "Linear Rec.709" if is_linear else "sRGB"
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
