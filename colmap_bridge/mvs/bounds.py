"""Per-pixel depth bounds for the matchers, from the visual hull (the ``hull`` stage writes them).

A pixel whose ray misses the dilated hull sees no subject: the matcher skips it. Elsewhere the
search starts inside the ray's (near, far) and whatever ends outside it is dropped. Without a
bounds file a matcher runs exactly as before.

The hull only ever narrows the image's own range (the user's, or workspace.json's from the sparse
points or the working volume), never widens it: cameras that all face the subject from one side
(a face rig) cannot see its back, so there the hull ends at the working box, generously behind
the subject (on the sample about 100 mm behind its deepest point, where the sparse points' range
ends 0-15 mm past it). Searching that far made PatchMatch's wrong depths commoner, not rarer
(sample at 320 px, seeds 0-2: 3.90-4.23 % without bounds, 4.36-4.61 % with the hull's range
replacing the image's; bench_volume): at the occluding contours the windows straddle the dark
backdrop, and planes propagated from grazing neighbours that land behind the subject match the
contour as well as the surface does. Only where the image has no range of its own does the hull
give it one.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..volume.workspace import read_depth_bounds


@dataclass
class DepthBounds:
    near: np.ndarray  # (H, W) mm; 0 where the ray misses the hull
    far: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.far > 0

    def narrow(self, active: np.ndarray, dmin: float | None, dmax: float | None, fixed: bool
               ) -> tuple[np.ndarray, float, float]:
        """Pixels to match and the image's depth range: the hull's range cut to the image's own
        (``dmin``, ``dmax``; None where it has none). An own range the hull misses entirely is a
        guess gone wrong unless the user gave it (``fixed``): then nothing is matched."""
        active = active & self.hit
        if not active.any():
            return active, (dmin or 0.0), (dmax or 0.0)
        lo, hi = float(self.near[active].min()), float(self.far[active].max())
        if dmin is not None and dmax is not None:
            if max(lo, dmin) < min(hi, dmax):
                lo, hi = max(lo, dmin), min(hi, dmax)
            elif fixed:
                return np.zeros_like(active), dmin, dmax
        return active, max(lo, 1e-3), hi

    def spread(self, depth: np.ndarray, dmin: float, dmax: float) -> None:
        """Random depths drawn over (dmin, dmax) moved into each pixel's own range (cut to the
        image's), in place."""
        set_ = (depth > 0) & self.hit
        u = (depth[set_] - dmin) / max(dmax - dmin, 1e-12)
        near = np.clip(self.near[set_], dmin, dmax)
        far = np.clip(self.far[set_], dmin, dmax)
        depth[set_] = near + np.clip(u, 0.0, 1.0) * (far - near)

    def clip(self, depth: np.ndarray) -> np.ndarray:
        """Depths outside their pixel's range set to 0 (no depth)."""
        ok = self.hit & (depth >= self.near) & (depth <= self.far)
        return np.where(ok, depth, 0.0)


def _resample(near: np.ndarray, far: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Bounds at another image size, widened so that each pixel's range holds its neighbours' (the
    coarse level's pixel covers several of the full size's)."""
    h, w = shape
    big = np.float32(np.finfo(np.float32).max)
    n = np.where(far > 0, near, big).astype(np.float32)
    f = far.astype(np.float32)
    kernel = np.ones((3, 3), np.uint8)
    n = cv2.resize(cv2.erode(n, kernel), (w, h), interpolation=cv2.INTER_NEAREST)
    f = cv2.resize(cv2.dilate(f, kernel), (w, h), interpolation=cv2.INTER_NEAREST)
    miss = (f <= 0) | (n >= big)
    return np.where(miss, 0.0, n), np.where(miss, 0.0, f)


def hull_bounds(ws, name: str, shape: tuple[int, int]) -> DepthBounds | None:
    """The bounds of image ``name`` at ``shape`` (H, W), or None when the workspace has none."""
    b = read_depth_bounds(ws, name)
    if b is None:
        return None
    near, far = b
    if near.shape != tuple(shape):
        near, far = _resample(near, far, shape)
    return DepthBounds(near.astype(np.float64), far.astype(np.float64))


def clip_to_hull(ws, names: list[str], kind: str) -> int:
    """Drop the depths outside each image's hull bounds from maps a matcher has written (one that
    cannot narrow its own search, such as seed-and-grow's disparity growth); returns how many went.
    Maps of images without bounds are left as they are."""
    dropped = 0
    for name in names:
        if not ws.map_path(name, kind, "depth").is_file():
            continue
        depth = ws.read_map(name, kind)
        bounds = hull_bounds(ws, name, depth.shape)
        if bounds is None:
            continue
        kept = bounds.clip(depth).astype(depth.dtype)
        gone = int(((depth > 0) & (kept <= 0)).sum())
        if gone:
            ws.write_map(name, kind, kept)
            dropped += gone
    return dropped
