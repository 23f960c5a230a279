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


@dataclass(frozen=True)
class Cluttered:
    """The subject with small speckled spheres beside it (a stand's knobs, dust, a prop): real,
    matchable surface that a subject mask leaves out, so a hull from masks rules it out and
    fused points on it are floaters to drop. Renders like :class:`Ellipsoid`."""

    subject: Ellipsoid
    spheres: tuple[Ellipsoid, ...]

    @property
    def members(self) -> tuple[Ellipsoid, ...]:
        return (self.subject,) + self.spheres

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        return np.min([m.intersect(origin, dirs) for m in self.members], axis=0)

    def _owner(self, points: np.ndarray) -> np.ndarray:
        """Index of the member each surface point lies on (the one whose implicit form is nearest 1)."""
        off = [np.abs(np.linalg.norm((points - np.asarray(m.centre)) / np.asarray(m.axes), axis=1) - 1.0)
               for m in self.members]
        return np.argmin(off, axis=0)

    def _per_member(self, points: np.ndarray, fn: str, width: int | None) -> np.ndarray:
        owner = self._owner(points)
        out = np.zeros((len(points),) if width is None else (len(points), width))
        for i, m in enumerate(self.members):
            sel = owner == i
            if sel.any():
                out[sel] = getattr(m, fn)(points[sel])
        return out

    def normal(self, points: np.ndarray) -> np.ndarray:
        return self._per_member(points, "normal", 3)

    def speckle(self, points: np.ndarray) -> np.ndarray:
        return self._per_member(points, "speckle", None)

    def albedo(self, points: np.ndarray) -> np.ndarray:
        return self._per_member(points, "albedo", 3)


def clutter_spheres(cameras: list[CalibratedCamera], subject: Ellipsoid, count: int, *, radius_mm: float = 6.0,
                    gap_px: float = 8.0, seed: int = 0) -> tuple[Ellipsoid, ...]:
    """``count`` spheres beside the subject where stereo will match them: inside every camera's
    image, no nearer to a camera than the subject's nearest point nor farther than its centre (in
    the depth range its sparse points give), and clear of the subject's outline in every image by
    ``gap_px`` (so that its mask and the spheres' pixels never touch)."""
    rng = np.random.default_rng(seed + 7)
    axes, centre = np.asarray(subject.axes), np.asarray(subject.centre)
    d = rng.normal(size=(4000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    outline = centre + d * axes
    cand = centre + rng.uniform(-2.5, 2.5, size=(20000, 3)) * axes
    ok = np.linalg.norm((cand - centre) / axes, axis=1) > 1.2
    for cam in cameras:
        R, t, K = cam.rotation, cam.translation, cam.K
        zc = (cand @ R.T + t)[:, 2]
        zs = (outline @ R.T + t)[:, 2]
        zmid = float((centre @ R.T + t)[2])
        ok &= (zc > zs.min()) & (zc < zmid)
        uv = (cand @ R.T + t) @ K.T
        uv = uv[:, :2] / uv[:, 2:3]
        us = (outline @ R.T + t) @ K.T
        us = us[:, :2] / us[:, 2:3]
        r_px = radius_mm * K[0, 0] / np.maximum(zc, 1e-9)
        m = r_px + gap_px
        ok &= (uv[:, 0] > m) & (uv[:, 1] > m) & (uv[:, 0] < cam.width - m) & (uv[:, 1] < cam.height - m)
        # clear of the subject's image: farther from every outline sample than the sphere's radius + gap
        near = np.full(len(cand), np.inf)
        for chunk in np.array_split(np.flatnonzero(ok), max(1, ok.sum() // 2000)):
            if len(chunk):
                near[chunk] = np.sqrt(((uv[chunk, None] - us[None]) ** 2).sum(-1)).min(axis=1)
        ok &= near > m + 2.0
    picked: list[np.ndarray] = []
    for p in cand[ok]:
        if all(np.linalg.norm(p - q) > 4 * radius_mm for q in picked):
            picked.append(p)
        if len(picked) == count:
            break
    if len(picked) < count:
        raise ValueError(f"room for only {len(picked)} clutter spheres beside the subject, {count} asked")
    return tuple(Ellipsoid(axes=(radius_mm,) * 3, centre=tuple(map(float, p)), seed=seed + 11 + i)
                 for i, p in enumerate(picked))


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
                       corner_distortion_px: float = 5.0, pixel_size_mm: float = 0.0048, clutter: int = 0) -> Path:
    """Write a capture folder (``calib/calib_*.tka``, ``frame_NNN/STEREO_1A_NNN.png`` ...).

    ``clutter``: that many speckled spheres beside the subject (:func:`clutter_spheres`), and
    the subject's own masks in COLMAP's convention (``masks/frame_NNN/<image>.png``, 255 where
    the subject is the first surface a pixel's ray meets)."""
    import cv2

    out = Path(out)
    fx = 2600.0 * width / 1280
    cameras = face_rig(width=width, height=height, fx=fx, corner_distortion_px=corner_distortion_px, seed=seed)
    for cam in cameras:
        write_tka(out / "calib" / f"calib_{cam.name}.tka", cam, pixel_size_mm=pixel_size_mm)
    for f in range(frames):
        subject = Ellipsoid(centre=(0.0, 0.0, 2.0 * f), seed=seed)
        scene = Cluttered(subject, clutter_spheres(cameras, subject, clutter, seed=seed)) if clutter else subject
        for i, cam in enumerate(cameras):
            colour = cam.name.endswith("C")
            img, depth = render(cam, scene, colour=colour, seed=seed * 100 + f * 10 + i)
            prefix = "TEXTURE" if colour else "STEREO"
            name = f"frame_{f:03d}/{prefix}_{cam.name}_{f:03d}.png"
            path = out / name
            path.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(path), img[..., ::-1] if colour else img)
            if clutter:
                _, own = render(cam, subject, colour=False, noise=0.0)
                mask = (own > 0) & (np.abs(own - depth) < 1e-3)
                (out / "masks" / name).parent.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(out / "masks" / f"{name}.png"), mask.astype(np.uint8) * 255)
    return out
