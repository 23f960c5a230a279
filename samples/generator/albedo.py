"""The colour cameras' detailed skin albedo (issue 20): a procedural function of the surface point.

The albedo is defined on the subject's rest pose (world mm; y up, face +z), so it moves with the
skin from frame to frame: a point's albedo is that of the same (triangle, barycentric) point on
the rest mesh. It carries what a texture bake must keep: a smooth skin tint, pores (0.7 mm
cells), freckles over the cheeks and nose, eyebrows made of strands, a hair-line with strands
above it, and the lips' sharp edge. ``detail`` scales every fine feature (2: twice as coarse,
for reduced-size captures whose pixels are twice as large on the skin).

What the colour cameras see is this albedo under the generator's key light
(``shaded``: albedo x (AMBIENT + DIFFUSE max(0, n.l)) with the smooth-shaded normal), the same for
every camera (no specular term): the view-independent colour a perfect bake holds. The capture
records the model in ``ground_truth/texture.json`` (:func:`texture_record`) and
:func:`texture_truth` turns a capture folder back into that colour at any surface point.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

SKIN = np.array([0.55, 0.36, 0.28])  # linear RGB
HAIR = np.array([0.055, 0.038, 0.028])
LIPS = np.array([0.42, 0.16, 0.15])
AMBIENT, DIFFUSE = 0.35, 0.65  # the colour cameras' key light: albedo x (AMBIENT + DIFFUSE max(0, n.l))
MODEL = "samples.generator.albedo:skin_albedo"


def value_noise(points: np.ndarray, cell, seed: int) -> np.ndarray:
    """Smooth noise in [0, 1] at (n,3) points (mm) over a hashed lattice of ``cell`` mm per axis."""
    q = np.asarray(points, dtype=np.float64) / np.asarray(cell, dtype=np.float64)
    base = np.floor(q)
    t = q - base
    t = t * t * (3 - 2 * t)
    i = base.astype(np.int64)
    out = np.zeros(len(q))
    for corner in range(8):
        d = np.array([(corner >> k) & 1 for k in range(3)])
        c = (i + d).astype(np.uint64)
        h = (c[:, 0] * np.uint64(73856093)) ^ (c[:, 1] * np.uint64(19349663)) ^ (c[:, 2] * np.uint64(83492791)) \
            ^ np.uint64(seed * 2654435761 % 2**32)
        h ^= h >> np.uint64(33)
        h *= np.uint64(0xFF51AFD7ED558CCD)
        h ^= h >> np.uint64(33)
        value = (h >> np.uint64(11)).astype(np.float64) / 2.0**53
        w = np.prod(np.where(d == 1, t, 1 - t), axis=1)
        out += w * value
    return out


def _smooth(x, lo, hi):
    t = np.clip((x - lo) / (hi - lo), 0, 1)
    return t * t * (3 - 2 * t)


def skin_albedo(points: np.ndarray, detail: float = 1.0, seed: int = 0, tone: float = 1.0) -> np.ndarray:
    """Linear RGB albedo (n,3) at rest-pose surface points (n,3) of a head (mm; y up, face +z):
    skin tint, pores, freckles, eyebrow strands, a hair-line with strands, the lips' sharp edge;
    ``tone`` < 1 darkens the skin (not the hair)."""
    p = np.asarray(points, dtype=np.float64)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    ax = np.abs(x)
    front = _smooth(z, 0.0, 40.0)
    s = detail
    rgb = np.tile(SKIN * tone, (len(p), 1)) * (1 + 0.16 * (value_noise(p, (22.0,) * 3, seed) - 0.5))[:, None]
    pores = _smooth(value_noise(p, (0.7 * s,) * 3, seed + 1), 0.62, 0.9)
    rgb *= (1 - 0.14 * pores)[:, None]
    zone = front * np.exp(-0.5 * (((ax - 30) / 22) ** 2 + ((y + 2) / 20) ** 2))
    speck = value_noise(p, (1.6 * s,) * 3, seed + 2)
    freckle = _smooth(speck, 0.62, 0.68) * np.clip(1.5 * zone, 0, 1)
    rgb *= 1 - freckle[:, None] * np.array([0.30, 0.42, 0.48])
    brow_y = 44.0 - 0.012 * (ax - 28.0) ** 2
    half = 3.8 * _smooth(ax, 10.0, 18.0) * (1 - _smooth(ax, 42.0, 52.0))
    brow = front * _smooth(half - np.abs(y - brow_y), -0.6 * s, 0.6 * s) * _smooth(half, 0.0, 1.0)
    strands = value_noise(np.stack([x * 0.94 + y * 0.34 * np.sign(x), y, z], axis=1), (3.5 * s, 0.32 * s, 0.32 * s),
                          seed + 4)
    dark = brow * (0.45 + 0.55 * _smooth(strands, 0.3, 0.7))
    rgb = rgb * (1 - dark[:, None]) + dark[:, None] * HAIR * 1.6
    edge = 72.0 - 0.004 * x * x + 1.6 * s * (value_noise(p, (3.0 * s,) * 3, seed + 5) - 0.5)
    hair = _smooth(y - edge, -0.5 * s, 0.5 * s)
    hair_colour = HAIR * (0.65 + 0.7 * value_noise(p, (0.3 * s, 5.0 * s, 0.3 * s), seed + 6))[:, None]
    rgb = rgb * (1 - hair[:, None]) + hair[:, None] * hair_colour
    lip = front * _smooth(1.0 - ((x / 18.5) ** 2 + ((y + 48.0) / 6.5) ** 2), -0.06, 0.06)
    lip_colour = LIPS * (0.85 + 0.3 * value_noise(p, (0.45 * s, 2.5 * s, 0.45 * s), seed + 7))[:, None]
    rgb = rgb * (1 - lip[:, None]) + lip[:, None] * lip_colour
    return np.clip(rgb, 0.004, 0.95)


def light_term(normals: np.ndarray, light_dir: np.ndarray) -> np.ndarray:
    """(n,) the key light's factor at unit normals (n,3)."""
    return AMBIENT + DIFFUSE * np.maximum(0.0, np.asarray(normals) @ np.asarray(light_dir, dtype=np.float64))


def at_points(values: np.ndarray, faces: np.ndarray, triangles: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Per-vertex ``values`` (V,c) interpolated at (triangle (k,), barycentric (k,3)) points."""
    return np.einsum("kj,kjc->kc", np.asarray(bary, dtype=np.float64), np.asarray(values)[np.asarray(faces)[triangles]])


def shaded(rest: np.ndarray, faces: np.ndarray, normals: np.ndarray, triangles: np.ndarray, bary: np.ndarray,
           light_dir: np.ndarray, *, detail: float = 1.0, seed: int = 0, tone: float = 1.0) -> np.ndarray:
    """Linear RGB (k,3) the colour cameras see at surface points given as (triangle, barycentric):
    the albedo at the same point of the rest mesh ``rest`` (V,3) x the key light at the normal
    interpolated from the posed mesh's vertex ``normals`` (V,3), renormalised (smooth shading)."""
    n = at_points(normals, faces, triangles, bary)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    albedo = skin_albedo(at_points(rest, faces, triangles, bary), detail, seed, tone)
    return albedo * light_term(n, light_dir)[:, None]


def texture_record(*, detail: float, seed: int, tone: float, light_dir: np.ndarray) -> dict:
    """What ``ground_truth/texture.json`` says: enough to recompute the colour cameras' truth."""
    return {"model": MODEL, "detail": float(detail), "seed": int(seed), "tone": float(tone),
            "light_dir": [float(v) for v in light_dir], "ambient": AMBIENT, "diffuse": DIFFUSE,
            "space": "albedo of the rest pose (frame_000's mesh.ply, world mm) at the same triangle and "
                     "barycentric point; seen colour = albedo x (ambient + diffuse max(0, n.l)), n the smoothly "
                     "interpolated area-weighted vertex normal of the frame's mesh, outwards"}


def texture_truth(capture: str | Path, frame: str = "000"):
    """A function (triangles (k,), barycentrics (k,3)) -> linear RGB (k,3) of what the colour
    cameras of ``capture`` (a folder with ground_truth/texture.json) see on the frame's true mesh."""
    from colmap_bridge.meshio import read_mesh

    from .rasterized import vertex_normals

    gt = Path(capture) / "ground_truth"
    record = json.loads((gt / "texture.json").read_text())
    if record.get("model") != MODEL:
        raise ValueError(f"{gt / 'texture.json'}: model {record.get('model')!r}, expected {MODEL!r}")
    rest, faces = read_mesh(gt / "frame_000" / "mesh.ply")
    posed, _ = read_mesh(gt / f"frame_{frame}" / "mesh.ply")
    normals = vertex_normals(posed, faces)

    def truth(triangles: np.ndarray, bary: np.ndarray) -> np.ndarray:
        return shaded(rest, faces, normals, triangles, bary, np.asarray(record["light_dir"]),
                      detail=record["detail"], seed=record["seed"], tone=record["tone"])

    return truth
