"""Procedural subjects as closed triangle meshes in world millimetres (numpy only).

World frame: y up, the subject's front faces +z (towards the rig), centred near the origin.
"""
from __future__ import annotations

import numpy as np


def sphere_grid(n_theta: int, n_phi: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit-sphere directions on a latitude/longitude grid plus its triangles (poles included)."""
    theta = np.linspace(0, np.pi, n_theta + 1)[1:-1]  # from +y (top) down
    phi = np.linspace(-np.pi, np.pi, n_phi, endpoint=False)  # 0 faces +z
    t, p = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)], axis=-1).reshape(-1, 3)
    d = np.vstack([[0.0, 1.0, 0.0], d, [0.0, -1.0, 0.0]])
    ring = lambda i, j: 1 + i * n_phi + (j % n_phi)  # noqa: E731
    faces = []
    last = len(d) - 1
    for j in range(n_phi):
        faces.append([0, ring(0, j + 1), ring(0, j)])
        faces.append([last, ring(n_theta - 2, j), ring(n_theta - 2, j + 1)])
    i, j = np.meshgrid(np.arange(n_theta - 2), np.arange(n_phi), indexing="ij")
    a, b = ring(i, j).ravel(), ring(i, j + 1).ravel()
    c, e = ring(i + 1, j).ravel(), ring(i + 1, j + 1).ravel()
    quads = np.concatenate([np.stack([a, b, e], 1), np.stack([a, e, c], 1)])
    return d, np.vstack([np.array(faces), quads])


def _bump(x, y, cx, cy, sx, sy, h):
    return h * np.exp(-0.5 * (((x - cx) / sx) ** 2 + ((y - cy) / sy) ** 2))


def face(resolution: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A life-size head with a face: nose, eye sockets, brows, cheeks, lips, chin (about 150 x 210 x 190 mm)."""
    d, faces = sphere_grid(180 * resolution, 360 * resolution)
    axes = np.array([75.0, 105.0, 92.0])
    base = d * axes
    x, y, z = base[:, 0], base[:, 1], base[:, 2]
    front = np.clip(z / axes[2], 0, 1) ** 1.5
    disp = (
        _bump(x, y, 0, -2, 8, 24, 22) + _bump(x, y, 0, -24, 11, 8, 6)  # nose ridge and tip
        + _bump(x, y, 31, 24, 13, 10, -11) + _bump(x, y, -31, 24, 13, 10, -11)  # eye sockets
        + _bump(x, y, 30, 42, 20, 6, 4) + _bump(x, y, -30, 42, 20, 6, 4)  # brows
        + _bump(x, y, 40, -12, 16, 14, 5) + _bump(x, y, -40, -12, 16, 14, 5)  # cheeks
        + _bump(x, y, 0, -48, 19, 6, 5) + _bump(x, y, 0, -48, 21, 1.8, -2.5)  # lips and mouth line
        + _bump(x, y, 0, -80, 17, 12, 6)  # chin
    ) * front
    normal = d / axes
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return base + normal * disp[:, None], faces


def _sigmoid(x):
    return 0.5 * (1 + np.tanh(x))


def face_hard(resolution: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A head harder to capture than ``face``: surface that hides from some cameras and edges.

    A brow ridge over deep-set eyes, a nose with nostrils under its tip, full lips with a mouth
    line, ears standing 20 mm off the sides with a hollow inside, a chin over a neck (the jaw
    undercut), and hair 3 mm thick ending at a hairline (a ledge). About 150 x 260 x 200 mm.
    """
    d, faces = sphere_grid(270 * resolution, 540 * resolution)  # ~1 mm vertex spacing: nostrils are 3 mm wide
    axes = np.array([75.0, 105.0, 92.0])
    base = d * axes
    x, y, z = base[:, 0], base[:, 1], base[:, 2]
    front = np.clip(z / axes[2], 0, 1) ** 1.5
    disp = (
        _bump(x, y, 0, -2, 7, 24, 26) + _bump(x, y, 0, -24, 10, 8, 8)  # nose ridge and tip
        + _bump(x, y, 7, -31, 3.0, 2.5, -9) + _bump(x, y, -7, -31, 3.0, 2.5, -9)  # nostrils under the tip
        + _bump(x, y, 31, 24, 12, 9, -18) + _bump(x, y, -31, 24, 12, 9, -18)  # deep-set eye sockets
        + _bump(x, y, 30, 39, 22, 5, 9) + _bump(x, y, -30, 39, 22, 5, 9) + _bump(x, y, 0, 37, 10, 6, 5)  # brow ridge
        + _bump(x, y, 40, -12, 16, 14, 5) + _bump(x, y, -40, -12, 16, 14, 5)  # cheeks
        + _bump(x, y, 0, -46, 16, 4, 6) + _bump(x, y, 0, -54, 14, 4, 6)  # upper and lower lip
        + _bump(x, y, 0, -50, 20, 1.2, -4)  # mouth line
        + _bump(x, y, 0, -80, 16, 10, 9)  # chin
    ) * front
    side = np.clip(np.abs(d[:, 0]) - 0.75, 0, None) / 0.25  # 0 ahead of the cheek, 1 at the side
    ears = side * (_bump(z, y, -8, 5, 9, 22, 22) + _bump(z, y, -6, 3, 4, 9, -7))  # rim and hollow (concha)
    # hair on the top and back of the head, ending at a hairline high on the forehead and over the temples
    hairline = 68 - 48 * np.clip(np.abs(d[:, 0]) + np.clip(-d[:, 2], 0, 1), 0, 1)
    hair = 3.0 * _sigmoid((y - hairline) / 0.6) * (1 - side * (np.abs(y - 5) < 30))
    normal = d / axes
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    v = base + normal * (disp + ears + hair)[:, None]
    # the neck: below the chin the head narrows and runs on down
    t = np.clip((-d[:, 1] - 0.8) / 0.2, 0, 1)
    s = t * t * (3 - 2 * t)
    v[:, 0] *= 1 - 0.25 * s
    v[:, 2] *= 1 - 0.25 * s
    v[:, 1] -= 50 * s
    return v, faces


def blob(resolution: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A lumpy sculpture (radius about 95 mm): low-frequency harmonics, nothing face-like."""
    d, faces = sphere_grid(180 * resolution, 360 * resolution)
    theta = np.arccos(np.clip(d[:, 1], -1, 1))
    phi = np.arctan2(d[:, 0], d[:, 2])
    r = 95.0 * (1 + 0.10 * np.sin(3 * theta) * np.cos(2 * phi) + 0.06 * np.cos(5 * phi) * np.sin(theta) ** 2
                + 0.05 * np.cos(4 * theta))
    return d * r[:, None], faces


SUBJECTS = {"face": face, "blob": blob, "face_hard": face_hard}


def vertex_albedo(vertices: np.ndarray, seed: int, tone: float = 1.0) -> np.ndarray:
    """Skin-like RGB in [0, 1] per vertex: tint varying over the head plus freckle-scale detail;
    ``tone`` < 1 darkens the skin."""
    rng = np.random.default_rng(seed)
    k = rng.normal(0, 1, (24, 3)) / np.array([25.0, 25.0, 25.0])
    ph = rng.uniform(0, 2 * np.pi, 24)
    fine = np.sin(vertices @ k.T * 4 + ph).mean(axis=1)
    coarse = np.sin(vertices @ k[:6].T + ph[:6]).mean(axis=1)
    base = np.array([0.78, 0.56, 0.46])
    tint = np.stack([0.06 * coarse, 0.03 * coarse, -0.02 * coarse], axis=1)
    rgb = base + tint + 0.08 * fine[:, None]
    return np.clip(rgb if tone == 1.0 else rgb * tone, 0, 1)


def moved(vertices: np.ndarray, frame: int, seed: int) -> np.ndarray:
    """Small rigid motion of the subject for frame ``frame`` (frame 0 is the rest pose)."""
    if frame == 0:
        return vertices.copy()
    rng = np.random.default_rng(seed * 1000 + frame)
    angle = np.radians(rng.normal(0, 1.0, 3))
    cx, cy, cz = np.cos(angle)
    sx, sy, sz = np.sin(angle)
    r = (np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]) @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
         @ np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]))
    return vertices @ r.T + rng.normal(0, 1.5, 3)
