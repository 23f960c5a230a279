"""COLMAP pinhole cameras as Blender camera settings and object matrices (pure numpy).

Conventions. COLMAP: camera x right, y down, z forward; pixel (u, v) = (fx X/Z + cx, fy Y/Z + cy)
with the top-left pixel's centre at (0.5, 0.5). Blender: camera x right, y up, looking down -z;
the render covers [0, w] x [0, h] pixels, so the same continuous pixel coordinates carry over.

Blender's view plane (BKE_camera_params_compute_viewplane) with sensor_fit HORIZONTAL gives, at
unit depth, a pixel width of sensor_width / (lens * w) and a pixel height of that times
pixel_aspect_y / pixel_aspect_x; both shifts are in units of the image width. Hence
    lens / sensor_width = fx / w,      pixel_aspect_y / pixel_aspect_x = fx / fy,
    shift_x = (w/2 - cx) / w,          shift_y = (cy - h/2) / w * fx / fy.
HORIZONTAL is used for every camera, portrait or landscape, so no case depends on which side is
longer (AUTO fit normalises the shifts by the longer side instead, which for square pixels is the
same number on landscape images).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Blender camera axes expressed in COLMAP camera axes: a 180 degree turn about the camera's x axis.
CV_FROM_BLENDER_CAMERA = np.diag([1.0, -1.0, -1.0])
SENSOR_WIDTH_MM = 36.0


@dataclass(frozen=True)
class BlenderLens:
    lens: float  # mm, for sensor_width
    sensor_width: float
    sensor_height: float
    shift_x: float
    shift_y: float
    resolution: tuple[int, int]
    pixel_aspect: tuple[float, float]  # (x, y); Blender wants both >= 1
    sensor_fit: str = "HORIZONTAL"


def blender_lens(width: int, height: int, fx: float, fy: float, cx: float, cy: float,
                 sensor_width: float = SENSOR_WIDTH_MM) -> BlenderLens:
    """Blender camera data settings reproducing a pinhole camera exactly (see the module text)."""
    if min(width, height) <= 0 or min(fx, fy) <= 0:
        raise ValueError(f"{width=} {height=} {fx=} {fy=} but expected positive sizes and focal lengths")
    ratio = fx / fy  # pixel height / pixel width
    aspect = (1.0, ratio) if ratio >= 1.0 else (1.0 / ratio, 1.0)
    return BlenderLens(
        lens=fx * sensor_width / width,
        sensor_width=sensor_width,
        sensor_height=sensor_width * height * ratio / width,
        shift_x=(width / 2.0 - cx) / width,
        shift_y=(cy - height / 2.0) / width * ratio,
        resolution=(int(width), int(height)),
        pixel_aspect=aspect,
    )


def camera_matrix(cam_from_world_rotation: np.ndarray, cam_from_world_translation: np.ndarray,
                  scale: float = 1.0) -> np.ndarray:
    """(4,4) world_from_blender_camera for a COLMAP pose (world in the model's units, then x scale).

    No scale in the matrix itself: camera objects keep unit scale (their display size and clip
    distances stay meaningful); only the position is scaled.
    """
    rotation = np.asarray(cam_from_world_rotation, np.float64).reshape(3, 3)
    translation = np.asarray(cam_from_world_translation, np.float64).reshape(3)
    matrix = np.eye(4)
    matrix[:3, :3] = rotation.T @ CV_FROM_BLENDER_CAMERA
    matrix[:3, 3] = -scale * (rotation.T @ translation)
    return matrix


def up_from_cameras(rotations: np.ndarray) -> np.ndarray:
    """World 'up' of a rig: the mean of the cameras' -y image axes in world (rotations (n,3,3) cam_from_world).

    Rig cameras are mounted upright, so their image 'up' directions agree even when they converge.
    """
    rotations = np.asarray(rotations, np.float64).reshape(-1, 3, 3)
    up = -rotations[:, 1, :].sum(axis=0)  # row 1 of cam_from_world is the image y axis in world
    norm = np.linalg.norm(up)
    if norm < 1e-9:
        raise ValueError("the cameras' image up directions cancel out; no up direction can be derived")
    return up / norm


def zup_rotation(up: np.ndarray, forward: np.ndarray | None = None) -> np.ndarray:
    """(3,3) rotation taking `up` to +Z and, when given, the horizontal part of `forward` to +Y.

    With forward = the cameras' mean viewing direction, Blender's front view (which looks along +Y)
    shows the subject as the rig sees it.
    """
    z = np.asarray(up, np.float64) / np.linalg.norm(up)
    if forward is not None:
        y = np.asarray(forward, np.float64) - z * np.dot(forward, z)
    if forward is None or np.linalg.norm(y) < 1e-6:
        # Any horizontal axis: the world axis least aligned with up, made orthogonal.
        y = np.eye(3)[np.argmin(np.abs(z))]
        y = y - z * np.dot(y, z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return np.stack([x, y, z])  # rows: new axes in old coordinates, so R @ up = +Z


def viewing_direction(rotations: np.ndarray) -> np.ndarray:
    """Mean of the cameras' optical axes (+z of COLMAP's camera frame) in world."""
    rotations = np.asarray(rotations, np.float64).reshape(-1, 3, 3)
    return rotations[:, 2, :].sum(axis=0)


def image_plane_corners(width: int, height: int, fx: float, fy: float, cx: float, cy: float,
                        depth: float) -> np.ndarray:
    """(4,3) corners of the image rectangle at `depth` in Blender camera coordinates
    (bottom-left, bottom-right, top-right, top-left, as UV (0,0), (1,0), (1,1), (0,1))."""
    u = np.array([0.0, width, width, 0.0])
    v = np.array([height, height, 0.0, 0.0])
    x = (u - cx) / fx * depth
    y = (v - cy) / fy * depth
    cv = np.stack([x, y, np.full(4, depth)], axis=1)
    return cv @ CV_FROM_BLENDER_CAMERA.T
