"""Rig geometry: stereo pairs of any orientation, baselines, convergence.

A pair is two stereo cameras that see the same part of the working volume (rig/volume.py) from
places far enough apart to triangulate and close enough to match:

- baseline / depth between ``MIN_BASELINE_RATIO`` (0.002: about 0.1 degrees of triangulation angle;
  below it the two views are one viewpoint, such as a ring's 180-degree-rotated repeat of a view)
  and ``MAX_BASELINE_RATIO`` (1.0: about 53 degrees; wider, the two images of a surface differ too
  much for window matching). Depth is the median distance, along each camera's axis, of the volume
  both see;
- optical axes at most ``MAX_PAIR_CONVERGENCE_DEG`` apart;
- at least ``MIN_PAIR_OVERLAP`` of the volume either sees is seen by both.

A camera is in one pair at most (seed-and-grow writes one map per camera), and the shortest
baselines pair first: the most alike images match best (baselines within 1 % count as equal, and
then the cameras' order decides, so an evenly spaced ring pairs every camera). So a face rig's vertical pairs, a ring's
neighbours and a parallel pair all come out of the same rule, whatever the layout.
"""
from __future__ import annotations

import itertools
import math

import numpy as np

from ..calibration.camera import CalibratedCamera
from .model import StereoPair
from .volume import WorkingVolume, frustum_volume, visibility

MIN_BASELINE_RATIO = 0.002
MAX_BASELINE_RATIO = 1.0
MAX_PAIR_CONVERGENCE_DEG = 45.0
MIN_PAIR_OVERLAP = 0.5
BASELINE_TIE = 0.01  # relative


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


def orientation(a: CalibratedCamera, b: CalibratedCamera) -> str:
    """"vertical", "horizontal" or "oblique": how the baseline runs in the images (both cameras' view)."""
    share = vertical_share(a, b)
    d = b.center - a.center
    n = np.linalg.norm(d)
    if n == 0:
        return "none"
    across = min(abs((a.rotation @ d)[0]), abs((b.rotation @ d)[0])) / n
    return "vertical" if share >= 0.8 else "horizontal" if across >= 0.8 else "oblique"


def ordered(a: CalibratedCamera, b: CalibratedCamera) -> StereoPair:
    """The pair with its reference first: the camera whose partner lies towards its image +x or +y, by
    the larger of the two (a vertical pair's top camera, a horizontal pair's left one)."""
    d = a.rotation @ (b.center - a.center)
    main = d[0] if abs(d[0]) > abs(d[1]) else d[1]
    return StereoPair(a.name, b.name) if main > 0 else StereoPair(b.name, a.name)


def pair_geometry(a: CalibratedCamera, b: CalibratedCamera, volume: WorkingVolume | None,
                  seen: dict[str, np.ndarray] | None = None) -> dict:
    """Baseline, convergence, baseline/depth, orientation and volume overlap of two cameras."""
    if seen is None:
        seen = dict(zip((a.name, b.name), visibility([a, b], volume.samples))) if volume is not None else {}
    both = seen[a.name] & seen[b.name] if seen else np.zeros(0, bool)
    either = seen[a.name] | seen[b.name] if seen else np.zeros(0, bool)
    overlap = float(both.sum() / max(either.sum(), 1))
    base = baseline_mm(a, b)
    if both.any():
        pts = volume.samples[both]
        depth = 0.5 * (np.median(a.world_to_camera(pts)[:, 2]) + np.median(b.world_to_camera(pts)[:, 2]))
    else:
        depth = float("nan")
    return {"baseline_mm": base, "convergence_deg": convergence_deg(a, b), "depth_mm": float(depth),
            "baseline_depth_ratio": base / depth if depth > 0 else float("nan"), "orientation": orientation(a, b),
            "vertical_share": vertical_share(a, b), "overlap": overlap}


def pair_problems(geometry: dict) -> list[str]:
    """Why two cameras make no pair (empty: they do), in words."""
    g = geometry
    out = []
    ratio = g["baseline_depth_ratio"]
    if not np.isfinite(ratio):
        out.append("they see no common part of the working volume")
        return out
    if ratio < MIN_BASELINE_RATIO:
        out.append(f"near-zero baseline ({g['baseline_mm']:.1f} mm at {g['depth_mm']:.0f} mm depth, ratio {ratio:.4f} "
                   f"< {MIN_BASELINE_RATIO}): the views are taken from one place, no depth between them")
    if ratio > MAX_BASELINE_RATIO:
        out.append(f"baseline {g['baseline_mm']:.0f} mm is wider than the depth ({g['depth_mm']:.0f} mm, ratio "
                   f"{ratio:.2f} > {MAX_BASELINE_RATIO}): the images differ too much to match")
    if g["convergence_deg"] > MAX_PAIR_CONVERGENCE_DEG:
        out.append(f"optical axes {g['convergence_deg']:.0f}° apart (at most {MAX_PAIR_CONVERGENCE_DEG:.0f}°)")
    if g["overlap"] < MIN_PAIR_OVERLAP:
        out.append(f"they share only {g['overlap']:.0%} of the working volume they see")
    return out


def detect_pairs(cameras: list[CalibratedCamera], volume: WorkingVolume | None = None) -> list[StereoPair]:
    """Stereo pairs by geometry (see the module's notes), in the cameras' order of their references."""
    if len(cameras) < 2:
        return []
    volume = volume if volume is not None else frustum_volume(cameras)
    if volume is None:
        return []
    seen = dict(zip([c.name for c in cameras], visibility(cameras, volume.samples)))
    candidates = []
    for (i, a), (j, b) in itertools.combinations(enumerate(cameras), 2):
        if not pair_problems(pair_geometry(a, b, volume, seen)):
            # baselines within BASELINE_TIE of each other are equal (a ring's, a turntable's): then the cameras'
            # order decides, so neighbours pair 0-1, 2-3, ... and no camera is left between two taken ones
            candidates.append((round(math.log(baseline_mm(a, b)) / math.log1p(BASELINE_TIE)), i, j, a, b))
    used: set[str] = set()
    pairs = []
    for *_, a, b in sorted(candidates, key=lambda c: c[:3]):
        if a.name in used or b.name in used:
            continue
        used.update((a.name, b.name))
        pairs.append(ordered(a, b))
    order = {c.name: i for i, c in enumerate(cameras)}
    return sorted(pairs, key=lambda p: order[p.reference])


def sees(camera: CalibratedCamera, points: np.ndarray) -> np.ndarray:
    uv, z = camera.project(points)
    with np.errstate(invalid="ignore"):
        return (z > 0) & camera.in_image(uv) & np.all(np.isfinite(uv), axis=1)
