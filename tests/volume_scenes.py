"""Analytic scenes for the volume tests: rings of pinhole cameras, spheres (plain or dented)
with a view-independent texture, exact silhouettes and exact visual hulls."""
from __future__ import annotations

import numpy as np

from colmap_bridge.synthetic import _value_noise, look_at
from colmap_bridge.volume.cameras import PinholeCamera

_GRID = np.random.default_rng(5).random((64, 64, 64))


def ring(n: int, distance: float, size: int, focal: float, *, height: float = 0.0, phase: float = 0.0,
         target=(0.0, 0.0, 0.0)) -> list[PinholeCamera]:
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + phase
        centre = np.array([distance * np.sin(a), height, distance * np.cos(a)])
        r, t = look_at(centre, np.asarray(target, dtype=np.float64))
        k = np.array([[focal, 0, size / 2], [0, focal, size / 2], [0, 0, 1]])
        cams.append(PinholeCamera(K=k, R=r, t=t, width=size, height=size, name=f"c{height:+.0f}_{i}"))
    return cams


def texture(points: np.ndarray) -> np.ndarray:
    """Grey value noise with 6 mm and 3 mm cells, in 0.05..0.95."""
    v = 0.6 * _value_noise(_GRID, points / 6.0) + 0.4 * _value_noise(_GRID[::-1], points / 3.0)
    return np.clip(0.5 + 1.6 * (v - 0.5), 0.05, 0.95)


def _ball(o, d, c, r):
    oc = o - c
    b = d @ oc
    disc = b * b - (oc @ oc - r * r)
    s = np.sqrt(np.maximum(disc, 0))
    hit = disc > 0
    return np.where(hit, -b - s, np.inf), np.where(hit, -b + s, -np.inf)


class Sphere:
    def __init__(self, centre, radius, dent_centre=None, dent_radius=0.0):
        self.c = np.asarray(centre, dtype=np.float64)
        self.r = float(radius)
        self.dc = None if dent_centre is None else np.asarray(dent_centre, dtype=np.float64)
        self.dr = float(dent_radius)

    def first_hit(self, origin, dirs):
        """Distance along unit rays to the first surface point, inf on a miss."""
        a0, a1 = _ball(origin, dirs, self.c, self.r)
        if self.dc is None:
            return a0
        b0, b1 = _ball(origin, dirs, self.dc, self.dr)
        in_dent = (a0 > b0) & (a0 < b1)
        return np.where(in_dent, np.where(b1 < a1, b1, np.inf), a0)

    def distance(self, p):
        """Distance to the surface (exact away from the dent's rim)."""
        u = (p - self.c) / np.linalg.norm(p - self.c, axis=1, keepdims=True)
        d1 = np.abs(np.linalg.norm(p - self.c, axis=1) - self.r)
        if self.dc is None:
            return d1
        ok1 = np.linalg.norm(self.c + self.r * u - self.dc, axis=1) >= self.dr
        u2 = (p - self.dc) / np.linalg.norm(p - self.dc, axis=1, keepdims=True)
        ok2 = np.linalg.norm(self.dc + self.dr * u2 - self.c, axis=1) <= self.r
        d2 = np.abs(np.linalg.norm(p - self.dc, axis=1) - self.dr)
        return np.minimum(np.where(ok1, d1, np.inf), np.where(ok2, d2, np.inf))

    def inside(self, p, margin=0.0):
        """Points at least ``margin`` inside the solid."""
        ins = np.linalg.norm(p - self.c, axis=1) < self.r - margin
        if self.dc is not None:
            ins &= np.linalg.norm(p - self.dc, axis=1) > self.dr + margin
        return ins

    def render(self, cam: PinholeCamera, *, supersample: int = 3, noise: float = 1.0, seed: int = 0):
        """(uint8 image of the texture, bool silhouette at pixel centres)."""
        h, w, s = cam.height, cam.width, supersample
        off = (np.arange(s) + 0.5) / s
        us = (np.arange(w)[:, None] + off).ravel()
        vs = (np.arange(h)[:, None] + off).ravel()
        u, v = np.meshgrid(us, vs)
        kinv = np.linalg.inv(cam.K)
        rays = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3) @ kinv.T @ cam.R
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        t = self.first_hit(cam.centre, rays)
        hit = np.isfinite(t)
        val = np.zeros(len(t))
        val[hit] = texture(cam.centre + rays[hit] * t[hit, None])
        val = val.reshape(h, s, w, s).mean(axis=(1, 3))
        rng = np.random.default_rng(seed)
        img = np.clip(val * 255 + rng.normal(0, noise, val.shape), 0, 255).round().astype(np.uint8)
        return img, self.silhouette(cam)

    def silhouette(self, cam: PinholeCamera) -> np.ndarray:
        u, v = np.meshgrid(np.arange(cam.width) + 0.5, np.arange(cam.height) + 0.5)
        rays = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3) @ np.linalg.inv(cam.K).T @ cam.R
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        return np.isfinite(self.first_hit(cam.centre, rays)).reshape(cam.height, cam.width)


def exact_hull_field(cams: list[PinholeCamera], centre, radius, points) -> np.ndarray:
    """Signed distance (mm, approximately, positive inside) to the exact visual hull of a sphere:
    the intersection of the cones tangent to it from each camera centre."""
    g = np.full(len(points), np.inf)
    for cam in cams:
        v = points - cam.centre
        s = np.asarray(centre) - cam.centre
        dist = np.linalg.norm(s)
        cosang = v @ s / (np.linalg.norm(v, axis=1) * dist)
        ang = np.arccos(np.clip(cosang, -1, 1))
        g = np.minimum(g, (np.arcsin(radius / dist) - ang) * np.linalg.norm(v, axis=1))
    return g
