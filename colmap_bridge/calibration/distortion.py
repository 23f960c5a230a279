"""Lens distortion models on normalized image coordinates (x/z, y/z).

Tsai's model runs from distorted to undistorted coordinates, OpenCV's and COLMAP's the
other way. Each model here offers both directions so that any camera can be projected
exactly and fitted to a COLMAP model (see ``to_colmap``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NoDistortion:
    kind = "none"

    @property
    def is_identity(self) -> bool:
        return True

    def undistort(self, xd: np.ndarray) -> np.ndarray:
        return np.array(xd, dtype=np.float64)

    def distort(self, xu: np.ndarray) -> np.ndarray:
        return np.array(xu, dtype=np.float64)

    def coefficients(self) -> list[float]:
        return []


@dataclass(frozen=True)
class InverseRadial:
    """Tsai's radial model in normalized coordinates: ``x_u = x_d (1 + k1 r_d^2 + k2 r_d^4)``.

    With Tsai's kappa1 [1/mm^2] on sensor coordinates and focal length f [mm],
    ``k1 = kappa1 f^2`` (and ``k2 = K2 f^4`` for a quartic term).
    """

    k1: float
    k2: float = 0.0
    kind = "tsai"

    @property
    def is_identity(self) -> bool:
        return self.k1 == 0.0 and self.k2 == 0.0

    def coefficients(self) -> list[float]:
        return [self.k1, self.k2]

    def _scale(self, r2: np.ndarray) -> np.ndarray:
        return 1.0 + self.k1 * r2 + self.k2 * r2 * r2

    def undistort(self, xd: np.ndarray) -> np.ndarray:
        xd = np.asarray(xd, dtype=np.float64)
        r2 = np.sum(xd * xd, axis=-1, keepdims=True)
        return xd * self._scale(r2)

    def max_distorted_radius(self) -> float:
        """Largest r_d where r_u(r_d) still increases (inf when it always does)."""
        # d/dr [r (1 + k1 r^2 + k2 r^4)] = 1 + 3 k1 s + 5 k2 s^2, s = r^2
        roots = np.roots([5.0 * self.k2, 3.0 * self.k1, 1.0]) if self.k2 else (
            np.array([-1.0 / (3.0 * self.k1)]) if self.k1 < 0 else np.array([])
        )
        s = [r.real for r in np.atleast_1d(roots) if abs(r.imag) < 1e-12 and r.real > 0]
        return float(np.sqrt(min(s))) if s else float("inf")

    def distort(self, xu: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`undistort` by Newton on the radius; NaN beyond the fold."""
        xu = np.asarray(xu, dtype=np.float64)
        ru = np.linalg.norm(xu, axis=-1, keepdims=True)
        rmax = self.max_distorted_radius()
        rd = ru.copy()
        for _ in range(50):
            s = rd * rd
            g = rd * self._scale(s) - ru
            dg = 1.0 + 3.0 * self.k1 * s + 5.0 * self.k2 * s * s
            step = g / np.where(np.abs(dg) < 1e-12, 1e-12, dg)
            rd = np.clip(rd - step, 0.0, rmax if np.isfinite(rmax) else None)
            if np.all(np.abs(step) < 1e-15):
                break
        residual = np.abs(rd * self._scale(rd * rd) - ru)
        rd = np.where(residual <= 1e-9 * np.maximum(1.0, ru), rd, np.nan)
        ratio = np.divide(rd, ru, out=np.ones_like(ru), where=ru > 0)
        return xu * ratio


@dataclass(frozen=True)
class OpenCVDistortion:
    """OpenCV/COLMAP forward model: undistorted -> distorted (k1 k2 p1 p2 k3)."""

    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    kind = "opencv"

    @property
    def is_identity(self) -> bool:
        return not any(self.coefficients())

    def coefficients(self) -> list[float]:
        return [self.k1, self.k2, self.p1, self.p2, self.k3]

    def distort(self, xu: np.ndarray) -> np.ndarray:
        xu = np.asarray(xu, dtype=np.float64)
        x, y = xu[..., 0], xu[..., 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        dx = 2 * self.p1 * x * y + self.p2 * (r2 + 2 * x * x)
        dy = self.p1 * (r2 + 2 * y * y) + 2 * self.p2 * x * y
        return np.stack([x * radial + dx, y * radial + dy], axis=-1)

    def undistort(self, xd: np.ndarray) -> np.ndarray:
        """Fixed-point inversion refined by Newton steps with a numeric Jacobian."""
        xd = np.asarray(xd, dtype=np.float64)
        xu = xd.copy()
        eps = 1e-9
        for _ in range(100):
            f = self.distort(xu) - xd
            jx = (self.distort(xu + [eps, 0.0]) - self.distort(xu - [eps, 0.0])) / (2 * eps)
            jy = (self.distort(xu + [0.0, eps]) - self.distort(xu - [0.0, eps])) / (2 * eps)
            a, b, c, d = jx[..., 0], jy[..., 0], jx[..., 1], jy[..., 1]
            det = a * d - b * c
            step = np.stack([(d * f[..., 0] - b * f[..., 1]) / det, (-c * f[..., 0] + a * f[..., 1]) / det], axis=-1)
            xu = xu - step
            if np.all(np.abs(step) < 1e-15):
                break
        return xu


Distortion = NoDistortion | InverseRadial | OpenCVDistortion


def distortion_from_dict(kind: str, coefficients: list[float]) -> Distortion:
    """Rebuild a model from ``kind`` and ``coefficients`` as :func:`Distortion.coefficients` lists them."""
    if kind == "none":
        return NoDistortion()
    if kind == "tsai":
        return InverseRadial(*coefficients)
    if kind == "opencv":
        return OpenCVDistortion(*coefficients)
    raise ValueError(f"unknown distortion kind {kind!r}, expected 'none', 'tsai' or 'opencv'")
