"""Exact calibrated cameras -> COLMAP cameras.

COLMAP's models distort undistorted normalized coordinates; Tsai's undistort distorted ones.
The COLMAP coefficients are fitted so that, over the whole image, COLMAP's projection of
the ray through a pixel returns that pixel. The simplest model (PINHOLE, OPENCV, then the
rational FULL_OPENCV) whose maximum residual is within tolerance is chosen.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import CalibratedCamera

DEFAULT_TOLERANCE_PX = 0.01


@dataclass(frozen=True)
class ColmapCamera:
    model: str  # "PINHOLE" | "OPENCV" | "FULL_OPENCV"
    width: int
    height: int
    params: tuple[float, ...]
    max_residual_px: float  # max over the full image grid of |COLMAP(ray(pixel)) - pixel|

    def to_pycolmap(self, camera_id: int):
        import pycolmap

        return pycolmap.Camera(camera_id=camera_id, model=self.model, width=self.width, height=self.height, params=list(self.params))


def colmap_distort(model: str, params: tuple[float, ...], xu: np.ndarray) -> np.ndarray:
    """COLMAP's distortion of (N, 2) undistorted normalized coordinates (radial terms only
    for OPENCV/FULL_OPENCV with p1 = p2 = 0, as fitted here; tangential terms included)."""
    xu = np.asarray(xu, dtype=np.float64)
    if model == "PINHOLE":
        return xu.copy()
    x, y = xu[..., 0], xu[..., 1]
    r2 = x * x + y * y
    if model == "OPENCV":
        k1, k2, p1, p2 = params[4:8]
        radial = 1 + r2 * (k1 + r2 * k2)
    elif model == "FULL_OPENCV":
        k1, k2, p1, p2, k3, k4, k5, k6 = params[4:12]
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    else:
        raise ValueError(f"unsupported COLMAP model {model}")
    dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([x * radial + dx, y * radial + dy], axis=-1)


def image_grid(width: int, height: int, step_px: float) -> np.ndarray:
    """(N, 2) pixel positions covering the full image area [0, W] x [0, H], edges included."""
    us = np.linspace(0.0, width, int(np.ceil(width / step_px)) + 1)
    vs = np.linspace(0.0, height, int(np.ceil(height / step_px)) + 1)
    uu, vv = np.meshgrid(us, vs)
    return np.stack([uu.ravel(), vv.ravel()], axis=-1)


def residual_px(camera: CalibratedCamera, colmap: ColmapCamera, uv: np.ndarray) -> np.ndarray:
    """Per-pixel distance between a pixel and COLMAP's projection of its exact ray."""
    xu = camera.pixels_to_normalized(uv)
    xd = colmap_distort(colmap.model, colmap.params, xu)
    fx, fy, cx, cy = colmap.params[:4]
    back = np.stack([xd[..., 0] * fx + cx, xd[..., 1] * fy + cy], axis=-1)
    return np.linalg.norm(back - uv, axis=-1)


def _lawson(design: np.ndarray, target: np.ndarray, npts: int, iterations: int = 60) -> np.ndarray:
    """Approximate minimax solution of design @ k ~ target (rows: x then y residual of each point)."""
    w = np.ones(npts)
    best, best_err = None, np.inf
    scale = np.linalg.norm(design, axis=0)
    scale[scale == 0] = 1.0
    a = design / scale
    for _ in range(iterations):
        sw = np.sqrt(np.concatenate([w, w]))
        k, *_ = np.linalg.lstsq(a * sw[:, None], target * sw, rcond=None)
        r = a @ k - target
        e = np.hypot(r[:npts], r[npts:])
        if e.max() < best_err:
            best, best_err = k / scale, e.max()
        w = w * e
        total = w.sum()
        if total <= 0:
            break
        w /= total
    return best


def _fit_opencv(xd: np.ndarray, xu: np.ndarray, fx: float, fy: float) -> tuple[float, ...]:
    s = np.sum(xu * xu, axis=1)
    cols = [np.concatenate([fx * xu[:, 0] * s**p, fy * xu[:, 1] * s**p]) for p in (1, 2)]
    target = np.concatenate([fx * (xd[:, 0] - xu[:, 0]), fy * (xd[:, 1] - xu[:, 1])])
    k1, k2 = _lawson(np.stack(cols, axis=1), target, len(xd))
    return (k1, k2, 0.0, 0.0)


def _fit_full_opencv(xd: np.ndarray, xu: np.ndarray, fx: float, fy: float) -> tuple[float, ...]:
    # Linearized rational fit xu N(s) - xd D(s) = 0, re-weighted by 1/D so that the residual
    # approaches the true one (Sanathanan-Koerner), then minimax-weighted (Lawson).
    s = np.sum(xu * xu, axis=1)
    denom = np.ones_like(s)
    k = np.zeros(6)
    for _ in range(6):
        fxw, fyw = fx / denom, fy / denom
        cols = [np.concatenate([fxw * xu[:, 0] * s**p, fyw * xu[:, 1] * s**p]) for p in (1, 2, 3)]
        cols += [np.concatenate([-fxw * xd[:, 0] * s**p, -fyw * xd[:, 1] * s**p]) for p in (1, 2, 3)]
        target = np.concatenate([fxw * (xd[:, 0] - xu[:, 0]), fyw * (xd[:, 1] - xu[:, 1])])
        k = _lawson(np.stack(cols, axis=1), target, len(xd))
        new = 1 + s * (k[3] + s * (k[4] + s * k[5]))
        if np.any(new <= 0.05):
            break
        denom = new
    k1, k2, k3, k4, k5, k6 = k
    return (k1, k2, 0.0, 0.0, k3, k4, k5, k6)


def _monotonic(model: str, params: tuple[float, ...], xu: np.ndarray) -> bool:
    """COLMAP inverts its model numerically: the radial map must increase over the image."""
    r = np.linspace(0.0, np.linalg.norm(xu, axis=1).max() * 1.02, 2000)
    pts = np.stack([r, np.zeros_like(r)], axis=1)
    rd = colmap_distort(model, params, pts)[:, 0]
    return bool(np.all(np.diff(rd) > 0))


# fits already made, by everything they depend on: validating a rig and building its model both need
# every camera's fit (about 0.2 s of CPU each), so the second asks for them again
_FITS: dict[tuple, ColmapCamera] = {}
_FITS_KEPT = 256


def fit_colmap_camera(camera: CalibratedCamera, *, tolerance_px: float = DEFAULT_TOLERANCE_PX,
                      fit_step_px: float = 8.0, check_step_px: float = 2.0) -> ColmapCamera:
    """Fit the simplest COLMAP model reproducing ``camera`` within ``tolerance_px`` everywhere.

    When no model reaches the tolerance the most accurate one is returned; its
    ``max_residual_px`` tells by how much it misses. Depends on the image size, intrinsics and
    distortion only (not on the pose), and is remembered by them.
    """
    if camera.width <= 0 or camera.height <= 0:
        raise ValueError(f"camera {camera.name}: image size unknown; read it from the images first")
    key = (camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy, type(camera.distortion),
           camera.distortion, tolerance_px, fit_step_px, check_step_px)
    try:
        known = _FITS.get(key)
    except TypeError:  # a distortion model that cannot be hashed is fitted every time
        return _fit(camera, tolerance_px, fit_step_px, check_step_px)
    if known is None:
        known = _fit(camera, tolerance_px, fit_step_px, check_step_px)
        if len(_FITS) >= _FITS_KEPT:
            _FITS.clear()
        _FITS[key] = known
    return known


def _fit(camera: CalibratedCamera, tolerance_px: float, fit_step_px: float, check_step_px: float) -> ColmapCamera:
    base = (camera.fx, camera.fy, camera.cx, camera.cy)
    w, h = camera.width, camera.height
    check = image_grid(w, h, check_step_px)

    def finish(model: str, extra: tuple[float, ...]) -> ColmapCamera:
        cam = ColmapCamera(model, w, h, tuple(float(v) for v in base + extra), 0.0)
        return ColmapCamera(model, w, h, cam.params, float(residual_px(camera, cam, check).max()))

    if camera.distortion.is_identity:
        return finish("PINHOLE", ())
    if camera.distortion.kind == "opencv":
        k1, k2, p1, p2, k3 = camera.distortion.coefficients()
        return finish("OPENCV", (k1, k2, p1, p2)) if k3 == 0 else finish("FULL_OPENCV", (k1, k2, p1, p2, k3, 0.0, 0.0, 0.0))

    uv = image_grid(w, h, fit_step_px)
    xd = np.stack([(uv[:, 0] - camera.cx) / camera.fx, (uv[:, 1] - camera.cy) / camera.fy], axis=1)
    xu = camera.distortion.undistort(xd)
    best = None
    for model, fit in (("OPENCV", _fit_opencv), ("FULL_OPENCV", _fit_full_opencv)):
        extra = fit(xd, xu, camera.fx, camera.fy)
        if not _monotonic(model, base + extra, xu):
            continue
        cam = finish(model, extra)
        if best is None or cam.max_residual_px < best.max_residual_px:
            best = cam
        if cam.max_residual_px <= tolerance_px:
            return cam
    if best is None:
        raise ValueError(f"camera {camera.name}: no COLMAP model can represent its distortion over the image")
    return best
