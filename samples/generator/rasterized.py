"""A fast renderer of the generator's scenes without Blender: z-buffer rasterisation, same shading.

The Cycles scenes are emission only with no bounces, so every pixel's value is a function of the
surface point it sees: projector speckle x Lambert (no cast shadows, as the Cycles shader does not
trace them) for the stereo cameras, albedo (per vertex, or a function of the surface point) x a soft key light for the texture cameras.
This computes the same function directly: each pixel is sampled on an s x s grid in the camera's
own distorted pixels (a box filter over the pixel), each sample's surface point is the exact
intersection of its ray with the triangle the z-buffer found, normals are interpolated vertex
normals (smooth shading), and speckle patterns are sampled bilinearly. It takes seconds where
Cycles takes minutes on two cores, so the benchmark matrix can render its variants on demand.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from colmap_bridge.calibration.camera import CalibratedCamera
from colmap_bridge.evaluate.raster import rasterize

from .albedo import light_term

SUBSAMPLES = 3  # per axis and pixel
CHUNK = 1 << 20  # samples shaded at once (bounds the memory)


@dataclass
class Scene:
    """A mesh and how it is lit; ``projectors`` as in ``cycles.emission_material``."""

    vertices: np.ndarray
    faces: np.ndarray
    albedo: np.ndarray | None = None  # (V, 3) vertex colours for texture cameras
    # or the albedo as a function of surface points (triangles (k,), barycentrics (k,3)) -> (k,3):
    # detail finer than the triangles (albedo.skin_albedo on the rest pose)
    surface_albedo: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
    light_dir: np.ndarray | None = None
    projectors: list[dict] = field(default_factory=list)
    patterns: list[np.ndarray] = field(default_factory=list)
    grey: float = 0.8
    ambient: float = 0.04
    contrast: float = 0.85  # speckle level = (1 - contrast) + contrast * pattern
    falloff: float = 0.0  # projector light x (distance to the subject centre / distance) ** falloff
    normals: np.ndarray = field(init=False)

    def __post_init__(self):
        self.vertices = np.asarray(self.vertices, np.float64)
        self.faces = np.asarray(self.faces, np.int64)
        self.normals = vertex_normals(self.vertices, self.faces)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals, oriented away from the mesh's centroid side (outwards)."""
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    acc = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(acc, faces[:, k], n)
    acc /= np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-12)
    # the subjects' triangles may wind either way: point the normals outwards
    if np.sum(acc * (vertices - vertices.mean(axis=0))) < 0:
        acc = -acc
    return acc


def _surface(camera: CalibratedCamera, scene: Scene, flat: np.ndarray, ids: np.ndarray, depth: np.ndarray, s: int):
    """At samples ``flat`` (flat indices of hits in the supersampled image): world point, unit normal,
    barycentrics, face."""
    rows, cols = np.divmod(flat, ids.shape[1])
    uv = np.stack([(cols + 0.5) / s, (rows + 0.5) / s], axis=1)  # in the camera's own pixels
    xn = camera.pixels_to_normalized(uv)
    z = depth.ravel()[flat]
    pc = np.hstack([xn * z[:, None], z[:, None]])
    pw = (pc - camera.translation) @ camera.rotation
    face = ids.ravel()[flat]
    a, b, c = (scene.vertices[scene.faces[face, k]] for k in range(3))
    v0, v1, v2 = b - a, c - a, pw - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    den = d00 * d11 - d01 * d01
    bb = np.clip((d11 * d20 - d01 * d21) / den, 0, 1)
    bc = np.clip((d00 * d21 - d01 * d20) / den, 0, 1)
    ba = np.clip(1 - bb - bc, 0, 1)
    bary = np.stack([ba, bb, bc], axis=1)
    n = sum(bary[:, k, None] * scene.normals[scene.faces[face, k]] for k in range(3))
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return pw, n, bary, face


def _pattern_sample(pattern: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear lookup as Blender's Linear/CLIP image texture: (u, v) in [0, 1], v = 0 at the
    pattern's last row (Blender images run bottom-up), 0 outside."""
    size_y, size_x = pattern.shape
    x, y = u * size_x - 0.5, (1 - v) * size_y - 0.5
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = x - x0, y - y0
    out = np.zeros(len(u))
    for dy, wy in ((0, 1 - fy), (1, fy)):
        for dx, wx in ((0, 1 - fx), (1, fx)):
            r, c = y0 + dy, x0 + dx
            inside = (r >= 0) & (c >= 0) & (r < size_y) & (c < size_x)
            out[inside] += (wy * wx)[inside] * pattern[r[inside], c[inside]]
    return out


def _speckle(scene: Scene, pw: np.ndarray, n: np.ndarray) -> np.ndarray:
    total = np.zeros(len(pw))
    for proj, pattern in zip(scene.projectors, scene.patterns):
        rel = pw - np.asarray(proj["centre"])
        pc = rel @ np.asarray(proj["rotation"]).T
        with np.errstate(divide="ignore", invalid="ignore"):
            u = proj["focal"] * pc[:, 0] / pc[:, 2] + 0.5
            v = 0.5 - proj["focal"] * pc[:, 1] / pc[:, 2]
        ok = pc[:, 2] > 0
        tex = np.zeros(len(pw))
        tex[ok] = _pattern_sample(pattern, u[ok], v[ok])
        dist = np.linalg.norm(rel, axis=1)
        lam = np.maximum(0.0, -(n * rel).sum(1) / dist)
        light = ((1 - scene.contrast) + scene.contrast * tex) * lam
        if scene.falloff:
            light *= (np.linalg.norm(np.asarray(proj["centre"])) / dist) ** scene.falloff
        total += light
    return scene.grey * total + scene.ambient


def render_linear(camera: CalibratedCamera, scene: Scene, *, colour: bool, subsamples: int = SUBSAMPLES) -> np.ndarray:
    """Linear RGB (H, W, 3) float32 in the camera's distorted pixels; 0 where the subject is missed."""
    s = subsamples
    fine = camera.replace(width=camera.width * s, height=camera.height * s, fx=camera.fx * s, fy=camera.fy * s,
                          cx=camera.cx * s, cy=camera.cy * s)
    depth, ids = rasterize(fine, scene.vertices, scene.faces, pixel_offset=0.5)
    value = np.zeros((ids.size, 3))
    hits = np.flatnonzero(ids >= 0)
    for start in range(0, len(hits), CHUNK):
        flat = hits[start:start + CHUNK]
        pw, n, bary, face = _surface(camera, scene, flat, ids, depth, s)
        if colour:
            if scene.surface_albedo is not None:
                rgb = scene.surface_albedo(face, bary)
            else:
                rgb = sum(bary[:, k, None] * scene.albedo[scene.faces[face, k]] for k in range(3))
            value[flat] = rgb * light_term(n, scene.light_dir)[:, None]
        else:
            value[flat] = _speckle(scene, pw, n)[:, None]
    h, w = camera.height, camera.width
    return value.reshape(h, s, w, s, 3).mean(axis=(1, 3)).astype(np.float32)
