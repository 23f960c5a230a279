"""Small synthetic rig captures with exact ground truth, for tests, benchmarks and examples.

An analytic scene (a speckled ellipsoid "head") is ray-cast through the exact calibrated
camera model, so every pixel's surface point is known. This is the quick fixture; the
photo-real sample capture with Cycles is ``samples.generator``'s.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from colmap_bridge.calibration.camera import CalibratedCamera
from colmap_bridge.calibration.distortion import InverseRadial
from colmap_bridge.calibration.tka import write_tka

FACE_RIG = {  # name: (azimuth deg, height mm) around the subject
    "1A": (-34.0, 100.0), "1B": (-34.0, -100.0), "1C": (-20.0, 0.0),
    "2A": (34.0, 100.0), "2B": (34.0, -100.0), "2C": (20.0, 0.0),
}


def look_at(centre: np.ndarray, target: np.ndarray, up=(0.0, 1.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """cam_from_world (R, t) of a camera at ``centre`` looking at ``target``; image y points away from ``up``."""
    z = target - centre
    z = z / np.linalg.norm(z)
    x = np.cross(-np.asarray(up, dtype=np.float64), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    return r, -r @ centre


def rig_layout(*, azimuth_deg: float = 34.0, texture_azimuth_deg: float = 20.0, pair_baseline_mm: float = 200.0,
               pair_tilt_deg: float = 0.0, distance_mm: float = 800.0) -> dict[str, tuple[float, float]]:
    """{name: (azimuth deg, height mm)}: two vertical stereo pods at -/+ ``azimuth_deg`` whose A and B
    cameras are ``pair_baseline_mm`` apart around a midpoint raised by ``pair_tilt_deg``, a texture
    camera beside each. The defaults are FACE_RIG."""
    mid = distance_mm * np.tan(np.radians(pair_tilt_deg))
    half = pair_baseline_mm / 2
    out = {}
    for pod, sign in (("1", -1.0), ("2", 1.0)):
        out[f"{pod}A"] = (sign * azimuth_deg, mid + half)
        out[f"{pod}B"] = (sign * azimuth_deg, mid - half)
        out[f"{pod}C"] = (sign * texture_azimuth_deg, mid)
    return {name: out[name] for name in FACE_RIG}


def face_rig(*, width: int = 1280, height: int = 1024, fx: float = 2600.0, distance_mm: float = 800.0,
             corner_distortion_px: float = 5.0, seed: int = 0, layout: dict[str, tuple[float, float]] | None = None,
             principal_offset_px: tuple[float, float] = (0.0, 0.0),
             principal_spread_px: float = 8.0) -> list[CalibratedCamera]:
    """Six cameras like the legacy face system: pairs 1A/1B and 2A/2B, texture cameras 1C, 2C.

    ``layout`` places them (``rig_layout``; default FACE_RIG); principal points lie at the image
    centre + ``principal_offset_px`` + a random offset of ``principal_spread_px`` (standard deviation).
    """
    rng = np.random.default_rng(seed)
    cams = []
    for name, (az, h) in (layout or FACE_RIG).items():
        a = np.radians(az)
        centre = np.array([distance_mm * np.sin(a), h, distance_mm * np.cos(a)])
        r, t = look_at(centre, np.array([0.0, 0.0, 0.0]) + rng.normal(0, 3, 3))
        fxi = fx * (1 + rng.normal(0, 0.005))
        aspect = 1 + rng.normal(0, 0.001)
        cx = width / 2 + principal_offset_px[0] + rng.normal(0, principal_spread_px)
        cy = height / 2 + principal_offset_px[1] + rng.normal(0, principal_spread_px)
        rc = np.hypot(width / 2 / fxi, height / 2 / fxi)
        # barrel distortion of about corner_distortion_px at the corners
        k1 = corner_distortion_px / (fxi * rc**3) * (1 + rng.normal(0, 0.05))
        cams.append(CalibratedCamera(name=name, width=width, height=height, fx=fxi, fy=fxi / aspect, cx=cx, cy=cy,
                                     rotation=r, translation=t, distortion=InverseRadial(k1)))
    return cams


@dataclass(frozen=True)
class Ellipsoid:
    """The subject: an ellipsoid (mm) with a procedural 3-D speckle texture."""

    axes: tuple[float, float, float] = (80.0, 110.0, 95.0)
    centre: tuple[float, float, float] = (0.0, 0.0, 0.0)
    seed: int = 0

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Ray parameter of the first hit, (N,), inf on a miss."""
        a = np.asarray(self.axes)
        o = (origin - np.asarray(self.centre)) / a
        d = dirs / a
        qa = np.sum(d * d, axis=1)
        qb = 2 * d @ o
        qc = o @ o - 1
        disc = qb * qb - 4 * qa * qc
        with np.errstate(invalid="ignore"):
            t = (-qb - np.sqrt(disc)) / (2 * qa)
        return np.where((disc > 0) & (t > 0), t, np.inf)

    def normal(self, points: np.ndarray) -> np.ndarray:
        n = (points - np.asarray(self.centre)) / np.asarray(self.axes) ** 2
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def speckle(self, points: np.ndarray) -> np.ndarray:
        """Speckle intensity in [0, 1] at surface points (value noise over three octaves)."""
        rng = np.random.default_rng(self.seed)
        value = np.zeros(len(points))
        for cell, weight in ((1.2, 0.5), (2.5, 0.3), (5.0, 0.2)):
            grid = rng.random((64, 64, 64))
            value += weight * _value_noise(grid, points / cell)
        return np.clip((value - 0.5) * 2.2 + 0.5, 0.0, 1.0)

    def albedo(self, points: np.ndarray) -> np.ndarray:
        """Skin-like colour in [0, 1], (N, 3): smooth tint plus fine detail, no speckle."""
        rng = np.random.default_rng(self.seed + 1)
        grid = rng.random((64, 64, 64))
        fine = _value_noise(grid, points / 3.0)
        smooth = 0.5 + 0.5 * np.sin(points[:, 1:2] / 40.0 + np.array([0.0, 0.6, 1.2]))
        base = np.array([0.75, 0.55, 0.45])
        return np.clip(base * (0.7 + 0.3 * smooth) * (0.85 + 0.3 * fine[:, None]), 0, 1)


def _value_noise(grid: np.ndarray, p: np.ndarray) -> np.ndarray:
    n = grid.shape[0]
    f = np.floor(p)
    w = p - f
    w = w * w * (3 - 2 * w)
    i = f.astype(np.int64) % n
    j = (i + 1) % n
    out = np.zeros(len(p))
    for cx in (0, 1):
        for cy in (0, 1):
            for cz in (0, 1):
                ix = j[:, 0] if cx else i[:, 0]
                iy = j[:, 1] if cy else i[:, 1]
                iz = j[:, 2] if cz else i[:, 2]
                wt = (w[:, 0] if cx else 1 - w[:, 0]) * (w[:, 1] if cy else 1 - w[:, 1]) * (w[:, 2] if cz else 1 - w[:, 2])
                out += wt * grid[ix, iy, iz]
    return out


def render(camera: CalibratedCamera, scene: Ellipsoid, *, colour: bool, noise: float = 1.0, seed: int = 0,
           supersample: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """(image uint8 HxW or HxWx3, depth HxW float32 mm with 0 where the subject is missed)."""
    h, w = camera.height, camera.width
    s = supersample
    offs = (np.arange(s) + 0.5) / s
    us = (np.arange(w)[:, None] + offs[None, :]).ravel()
    vs = (np.arange(h)[:, None] + offs[None, :]).ravel()
    uu, vv = np.meshgrid(us, vs)
    xu = camera.pixels_to_normalized(np.stack([uu.ravel(), vv.ravel()], axis=1))
    rays_cam = np.hstack([xu, np.ones((len(xu), 1))])
    dirs = rays_cam @ camera.rotation  # R^T applied to each row
    t = scene.intersect(camera.center, dirs)
    hit = np.isfinite(t)
    pts = camera.center + dirs[hit] * t[hit, None]
    view = -dirs[hit] / np.linalg.norm(dirs[hit], axis=1, keepdims=True)
    shade = np.clip(np.einsum("ij,ij->i", scene.normal(pts), view), 0, 1)
    channels = 3 if colour else 1
    value = np.zeros((len(t), channels))
    tex = scene.albedo(pts) if colour else scene.speckle(pts)[:, None]
    value[hit] = tex * (0.35 + 0.65 * shade[:, None])
    value = value.reshape(h, s, w, s, channels).mean(axis=(1, 3))
    rng = np.random.default_rng(seed)
    img = np.clip(value * 255 + rng.normal(0, noise, value.shape), 0, 255).round().astype(np.uint8)
    depth = np.zeros(len(t))
    depth[hit] = t[hit]  # rays_cam has z = 1, so t is the camera z depth
    depth = depth.reshape(h, s, w, s)[:, s // 2, :, s // 2].astype(np.float32)
    return (img if colour else img[..., 0]), depth


def synthesize_capture(out: str | Path, *, width: int = 1280, height: int = 1024, frames: int = 1, seed: int = 0,
                       corner_distortion_px: float = 5.0, pixel_size_mm: float = 0.0048) -> Path:
    """Write a capture folder (``calib/calib_*.tka``, ``frame_NNN/STEREO_1A_NNN.png`` ...)."""
    import cv2

    out = Path(out)
    fx = 2600.0 * width / 1280
    cameras = face_rig(width=width, height=height, fx=fx, corner_distortion_px=corner_distortion_px, seed=seed)
    for cam in cameras:
        write_tka(out / "calib" / f"calib_{cam.name}.tka", cam, pixel_size_mm=pixel_size_mm)
    for f in range(frames):
        scene = Ellipsoid(centre=(0.0, 0.0, 2.0 * f), seed=seed)
        for i, cam in enumerate(cameras):
            colour = cam.name.endswith("C")
            img, _ = render(cam, scene, colour=colour, seed=seed * 100 + f * 10 + i)
            prefix = "TEXTURE" if colour else "STEREO"
            path = out / f"frame_{f:03d}" / f"{prefix}_{cam.name}_{f:03d}.png"
            path.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(path), img[..., ::-1] if colour else img)
    return out
