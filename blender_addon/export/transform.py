"""World (the bridge's millimetres, the rig's axes) to file coordinates: one matrix for every file.

The rotation takes the world's up vector onto the file's up axis and the direction the subject
faces (towards the cameras) onto the file's front axis, so it is a single well-defined rotation
for every up vector, opposite ones included (a smallest rotation between opposite vectors is a
half turn about any perpendicular axis: files written through different paths ended up a half
turn apart). Without a facing direction, or with one along the up vector, the facing direction
is the one the smallest rotation gives, with a half turn about the front axis for opposite
vectors. OBJ, PLY and glTF/GLB are all written with :meth:`ExportTransform.matrix`, and the
metadata records it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import TexturingError

AXES = {"X": (1, 0, 0), "Y": (0, 1, 0), "Z": (0, 0, 1), "-X": (-1, 0, 0), "-Y": (0, -1, 0), "-Z": (0, 0, -1)}
# The file axis the subject faces, for each up axis: glTF and OBJ (Y up) put the front towards +Z,
# a Z-up file (Blender's) towards -Y, which is what their front views show.
FRONT_AXES = {"Y": "Z", "-Y": "Z", "Z": "-Y", "-Z": "Y", "X": "Z", "-X": "Z"}
GLTF_FROM_BLENDER = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # Blender's glTF exporter (+Y up)


def _unit(v, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (3,) or not np.isfinite(a).all() or not np.linalg.norm(a) > 0:
        raise TexturingError(f"{v!r} is not a non-zero 3-vector", field=name)
    return a / np.linalg.norm(a)


def _frame(up: np.ndarray, front: np.ndarray) -> np.ndarray:
    """(3,3) orthonormal columns: up, front made perpendicular to up, and their cross product."""
    front = front - up * (front @ up)
    front /= np.linalg.norm(front)
    return np.stack([up, front, np.cross(up, front)], axis=1)


@dataclass(frozen=True, kw_only=True)
class ExportTransform:
    """How world coordinates become file coordinates.

    scale: multiplies lengths (0.001: millimetres -> metres). up: the world's up vector (the
    manifest's ``up``); up_axis: the file axis it becomes ("Y" for OBJ/glTF conventions, "Z" for
    Blender-style files). front: the world direction the subject faces (towards the cameras);
    it becomes the file's front axis (FRONT_AXES). None (or a direction along ``up``): see the module.
    """

    scale: float = 0.001
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    up_axis: str = "Y"
    front: tuple[float, float, float] | None = None

    def _axes(self) -> tuple[np.ndarray, np.ndarray]:
        if self.up_axis not in AXES:
            raise TexturingError(f"up axis {self.up_axis!r}, expected one of {', '.join(AXES)}", field="up_axis")
        return np.asarray(AXES[self.up_axis], dtype=np.float64), np.asarray(AXES[FRONT_AXES[self.up_axis]], np.float64)

    def world_front(self) -> np.ndarray:
        """(3,) unit world direction that becomes the file's front axis."""
        up = _unit(self.up, "up")
        file_up, file_front = self._axes()
        if self.front is not None:
            front = _unit(self.front, "front")
            if np.linalg.norm(front - up * (front @ up)) > 1e-6:
                return _frame(up, front)[:, 1]
        # the smallest rotation taking up onto the file's up; a half turn about the front axis when opposite
        c = float(up @ file_up)
        if c < -1 + 1e-12:
            smallest = 2 * np.outer(file_front, file_front) - np.eye(3)
        else:
            v = np.cross(up, file_up)
            vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
            smallest = np.eye(3) + vx + vx @ vx / (1 + c)
        return smallest.T @ file_front

    def rotation(self) -> np.ndarray:
        """(3,3) proper rotation file_from_world (without the scale)."""
        up = _unit(self.up, "up")
        file_up, file_front = self._axes()
        return _frame(file_up, file_front) @ _frame(up, self.world_front()).T

    def matrix(self) -> np.ndarray:
        """(4,4) file_from_world: file = M @ [x_world, 1] (scale included)."""
        m = np.eye(4)
        m[:3, :3] = self.rotation() * self.scale
        return m

    def points(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(p, np.float64) @ (self.rotation().T * self.scale)

    def directions(self, d: np.ndarray) -> np.ndarray:
        return np.asarray(d, np.float64) @ self.rotation().T

    def blender_points_for_gltf(self, p: np.ndarray) -> np.ndarray:
        """Coordinates to give Blender's glTF exporter (which turns Blender's Z up into glTF's Y up)
        so that the glTF holds exactly :meth:`points`."""
        return self.points(p) @ GLTF_FROM_BLENDER

    def to_dict(self) -> dict:
        front = self.world_front()
        return {"scale": self.scale, "up": list(self.up), "up_axis": self.up_axis,
                "front": [round(float(x), 9) for x in front], "front_axis": FRONT_AXES[self.up_axis],
                "file_from_world": self.matrix().round(12).tolist(),
                "convention": "file = file_from_world @ [x_world_mm, 1]; OBJ, PLY, glTF and GLB all use it"}


def facing_direction(vertices: np.ndarray, camera_centres: np.ndarray, *, min_agreement: float = 0.2
                     ) -> tuple[float, float, float] | None:
    """The direction a captured subject faces: the mean unit direction from its centroid to the
    cameras (vertices (n,3), camera_centres (c,3), world units); None when the cameras surround it
    (their directions cancel to less than ``min_agreement``)."""
    centres = np.asarray(camera_centres, dtype=np.float64).reshape(-1, 3)
    if not len(centres) or not len(vertices):
        return None
    d = centres - np.asarray(vertices, dtype=np.float64).mean(axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    mean = d.mean(axis=0)
    return tuple(float(x) for x in mean / np.linalg.norm(mean)) if np.linalg.norm(mean) >= min_agreement else None
