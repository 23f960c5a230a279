"""Rig geometry: vertical stereo pairs, baselines, convergence, the working volume."""
from __future__ import annotations

import itertools

import numpy as np

from ..calibration.camera import CalibratedCamera
from .model import StereoPair

# a baseline is "vertical" when at least this share of it runs along both cameras' image y axes
VERTICAL_SHARE = 0.8
# stereo partners look roughly the same way
MAX_PAIR_CONVERGENCE_DEG = 45.0


def baseline_mm(a: CalibratedCamera, b: CalibratedCamera) -> float:
    return float(np.linalg.norm(b.center - a.center))


def convergence_deg(a: CalibratedCamera, b: CalibratedCamera) -> float:
    """Angle between the optical axes."""
    c = np.clip(np.dot(a.viewing_direction, b.viewing_direction), -1.0, 1.0)
    return float(np.degrees(np.arccos(c)))


def vertical_share(a: CalibratedCamera, b: CalibratedCamera) -> float:
    """Smallest share of the baseline along image y, seen from either camera (1 = purely vertical)."""
    d = b.center - a.center
    n = np.linalg.norm(d)
    if n == 0:
        return 0.0
    return float(min(abs((a.rotation @ d)[1]), abs((b.rotation @ d)[1])) / n)


def detect_vertical_pairs(cameras: list[CalibratedCamera]) -> list[StereoPair]:
    """Pair cameras whose baseline runs along the image columns, shortest baselines first.

    The camera higher in the image (smaller y, image y points down) is the pair's top.
    """
    candidates = []
    for a, b in itertools.combinations(cameras, 2):
        if vertical_share(a, b) >= VERTICAL_SHARE and convergence_deg(a, b) <= MAX_PAIR_CONVERGENCE_DEG:
            candidates.append((baseline_mm(a, b), a, b))
    used: set[str] = set()
    pairs = []
    for _, a, b in sorted(candidates, key=lambda c: c[0]):
        if a.name in used or b.name in used:
            continue
        used.update((a.name, b.name))
        # b sits below a when its centre has positive y in a's frame
        below = (a.rotation @ (b.center - a.center))[1] > 0
        pairs.append(StereoPair(top=a.name, bottom=b.name) if below else StereoPair(top=b.name, bottom=a.name))
    order = {c.name: i for i, c in enumerate(cameras)}
    return sorted(pairs, key=lambda p: order[p.top])


def convergence_point(cameras: list[CalibratedCamera]) -> np.ndarray:
    """Least-squares point closest to all optical axes, (3,) mm."""
    a = np.zeros((3, 3))
    rhs = np.zeros(3)
    for cam in cameras:
        d = cam.viewing_direction
        p = np.eye(3) - np.outer(d, d)
        a += p
        rhs += p @ cam.center
    return np.linalg.lstsq(a, rhs, rcond=None)[0]


def volume_samples(centre: np.ndarray, radius_mm: float, n: int = 15) -> np.ndarray:
    """Points filling a ball, (M, 3) mm."""
    g = np.linspace(-radius_mm, radius_mm, n)
    pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    return centre + pts[np.linalg.norm(pts, axis=1) <= radius_mm]


def sees(camera: CalibratedCamera, points: np.ndarray) -> np.ndarray:
    uv, z = camera.project(points)
    with np.errstate(invalid="ignore"):
        return (z > 0) & camera.in_image(uv) & np.all(np.isfinite(uv), axis=1)
