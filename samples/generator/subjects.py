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


def blob(resolution: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A lumpy sculpture (radius about 95 mm): low-frequency harmonics, nothing face-like."""
    d, faces = sphere_grid(180 * resolution, 360 * resolution)
    theta = np.arccos(np.clip(d[:, 1], -1, 1))
    phi = np.arctan2(d[:, 0], d[:, 2])
    r = 95.0 * (1 + 0.10 * np.sin(3 * theta) * np.cos(2 * phi) + 0.06 * np.cos(5 * phi) * np.sin(theta) ** 2
                + 0.05 * np.cos(4 * theta))
    return d * r[:, None], faces


SUBJECTS = {"face": face, "blob": blob}


def vertex_albedo(vertices: np.ndarray, seed: int) -> np.ndarray:
    """Skin-like RGB in [0, 1] per vertex: tint varying over the head plus freckle-scale detail."""
    rng = np.random.default_rng(seed)
    k = rng.normal(0, 1, (24, 3)) / np.array([25.0, 25.0, 25.0])
    ph = rng.uniform(0, 2 * np.pi, 24)
    fine = np.sin(vertices @ k.T * 4 + ph).mean(axis=1)
    coarse = np.sin(vertices @ k[:6].T + ph[:6]).mean(axis=1)
    base = np.array([0.78, 0.56, 0.46])
    tint = np.stack([0.06 * coarse, 0.03 * coarse, -0.02 * coarse], axis=1)
    return np.clip(base + tint + 0.08 * fine[:, None], 0, 1)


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
