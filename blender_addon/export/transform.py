"""Axis and unit conversion for exported models (the bridge works in millimetres)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import TexturingError

AXES = {"X": (1, 0, 0), "Y": (0, 1, 0), "Z": (0, 0, 1), "-X": (-1, 0, 0), "-Y": (0, -1, 0), "-Z": (0, 0, -1)}


@dataclass(frozen=True, kw_only=True)
class ExportTransform:
    """How world coordinates become file coordinates.

    scale: multiplies lengths (0.001: millimetres -> metres). up: the world's up vector (the
    manifest's ``up``); up_axis: which file axis it becomes ("Y" for OBJ/glTF conventions, "Z"
    for Blender-style files). The rotation is the smallest one taking ``up`` onto ``up_axis``.
    """

    scale: float = 0.001
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    up_axis: str = "Y"

    def rotation(self) -> np.ndarray:
        if self.up_axis not in AXES:
            raise TexturingError(f"up axis {self.up_axis!r}, expected one of {', '.join(AXES)}", field="up_axis")
        a = np.asarray(self.up, dtype=np.float64)
        if a.shape != (3,) or not np.linalg.norm(a) > 0:
            raise TexturingError(f"up {self.up!r} is not a non-zero 3-vector", field="up")
        a = a / np.linalg.norm(a)
        b = np.asarray(AXES[self.up_axis], dtype=np.float64)
        v, c = np.cross(a, b), float(a @ b)
        if c < -1 + 1e-12:  # opposite: half turn about any axis perpendicular to a
            p = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 1.0, 0])
            p /= np.linalg.norm(p)
            return 2 * np.outer(p, p) - np.eye(3)
        vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        return np.eye(3) + vx + vx @ vx / (1 + c)

    def points(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(p, np.float64) @ (self.rotation().T * self.scale)

    def directions(self, d: np.ndarray) -> np.ndarray:
        return np.asarray(d, np.float64) @ self.rotation().T

    def to_dict(self) -> dict:
        return {"scale": self.scale, "up": list(self.up), "up_axis": self.up_axis}
