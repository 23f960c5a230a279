"""Blender cameras reproducing COLMAP pinhole cameras exactly, and the per-camera render settings."""
from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

from ..io import camera_math
from ..io.colmap_model import CameraView

# Render size lives on the scene, not the camera: each camera carries its own, applied when it
# becomes the scene camera (apply_render_settings, also run by a depsgraph handler).
RESOLUTION_KEY = "colmap_resolution"
PIXEL_ASPECT_KEY = "colmap_pixel_aspect"


def make_camera(view: CameraView, name: str, scale: float, clip: tuple[float, float],
                collection: bpy.types.Collection) -> bpy.types.Object:
    """A camera object for one posed image; its matrix is relative to the import's root (model world, scaled)."""
    lens = camera_math.blender_lens(view.width, view.height, view.fx, view.fy, view.cx, view.cy)
    data = bpy.data.cameras.new(name)
    data.sensor_fit = lens.sensor_fit
    data.sensor_width = lens.sensor_width
    data.sensor_height = lens.sensor_height
    data.lens = lens.lens
    data.shift_x, data.shift_y = lens.shift_x, lens.shift_y
    data.clip_start, data.clip_end = clip
    data[RESOLUTION_KEY] = list(lens.resolution)
    data[PIXEL_ASPECT_KEY] = list(lens.pixel_aspect)
    obj = bpy.data.objects.new(name, data)
    obj.matrix_basis = Matrix(camera_math.camera_matrix(view.rotation, view.translation, scale).tolist())
    obj["colmap_image"] = view.image_name
    obj["colmap_camera_id"] = view.camera_id
    obj["colmap_camera"] = view.camera_name
    collection.objects.link(obj)
    return obj


def apply_render_settings(scene: bpy.types.Scene, camera: bpy.types.Object | None = None) -> bool:
    """Set the scene's render size and pixel aspect from an imported camera (default: the scene camera).
    False when the camera was not made by this importer."""
    camera = camera or scene.camera
    if camera is None or camera.type != 'CAMERA' or RESOLUTION_KEY not in camera.data:
        return False
    (w, h), (ax, ay) = camera.data[RESOLUTION_KEY], camera.data[PIXEL_ASPECT_KEY]
    render = scene.render
    # Compare before writing (pixel aspects are float32 in Blender): a write triggers another depsgraph update.
    if (render.resolution_x, render.resolution_y) != (w, h):
        render.resolution_x, render.resolution_y = int(w), int(h)
    if abs(render.pixel_aspect_x - ax) > 1e-6 * ax or abs(render.pixel_aspect_y - ay) > 1e-6 * ay:
        render.pixel_aspect_x, render.pixel_aspect_y = float(ax), float(ay)
    return True


@bpy.app.handlers.persistent
def _follow_scene_camera(scene, _depsgraph=None):
    # Cheap when nothing changed: a dict lookup and a tuple comparison; writes only on a change.
    apply_render_settings(scene)


def register_handler() -> None:
    if _follow_scene_camera not in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.append(_follow_scene_camera)


def unregister_handler() -> None:
    if _follow_scene_camera in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.remove(_follow_scene_camera)


def clip_range(centres: np.ndarray) -> tuple[float, float]:
    """Clip distances from the rig's size (scene units): 1/100 to 100x the cameras' spread."""
    centres = np.asarray(centres, np.float64).reshape(-1, 3)
    spread = float(np.median(np.linalg.norm(centres - centres.mean(axis=0), axis=1))) if len(centres) > 1 else 0.0
    spread = spread if spread > 0 else 1.0
    return spread * 0.01, spread * 100.0
