"""The working volume: the part of space the rig's cameras see together, from their viewing frusta.

Optical axes of a parallel pair never meet, a ring's meet in one point that says nothing about how
large the subject may be, so the volume is not built from axes. It is the region that most of the
cameras see at once (``min_views``: three quarters of the most cameras any point is seen by, and at
least two, so a camera or two aimed off or cutting the subject at the border do not shrink it), and
where two of them still triangulate: the rays from two seeing cameras must differ by at least
``MIN_DISPARITY_SHARE`` of the image width (in angle), so a parallel pair's volume ends where its
disparity falls to 1 % of the width instead of running to infinity.

Found in two passes: rays through a grid of pixels of every camera, sampled at log-spaced depths
(the scale is unknown: millimetres to kilometres), give a first box; a regular grid in that box,
tightened twice, gives the volume as evenly spaced samples. A user box replaces all of it.
Distortion is ignored here (a few pixels at the image corners change no volume).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..calibration.camera import CalibratedCamera

MIN_DISPARITY_SHARE = 0.01  # of the image width; below it a pixel of matching error is most of the depth
VIEW_SHARE = 0.75  # of the largest number of cameras seeing one point
RAYS_PER_SIDE = 16
DEPTH_SAMPLES = 64
GRID = 24  # samples per axis of the final volume
MAX_FIRST_PASS_POINTS = 300_000  # rays are thinned on large rigs (domes) to stay near this


@dataclass(frozen=True)
class WorkingVolume:
    samples: np.ndarray  # (M, 3) world mm, evenly spaced points inside the volume
    cell_mm: np.ndarray  # (3,) spacing of the samples
    min_views: int  # cameras that see each sample (0 for a user box)
    source: str  # "frusta" or "box"

    @property
    def lo(self) -> np.ndarray:
        return self.samples.min(axis=0) - self.cell_mm / 2

    @property
    def hi(self) -> np.ndarray:
        return self.samples.max(axis=0) + self.cell_mm / 2

    @property
    def centre(self) -> np.ndarray:
        return self.samples.mean(axis=0)

    @property
    def radius_mm(self) -> float:
        """Radius of the ball around :attr:`centre` that holds the whole volume."""
        return float(np.linalg.norm(self.samples - self.centre, axis=1).max() + np.linalg.norm(self.cell_mm) / 2)

    def to_dict(self) -> dict:
        return {"centre_mm": self.centre.tolist(), "radius_mm": self.radius_mm, "box_mm": [self.lo.tolist(), self.hi.tolist()],
                "min_views": self.min_views, "source": self.source}


def _pinhole(cameras: list[CalibratedCamera]):
    K = np.stack([c.K for c in cameras])
    R = np.stack([c.rotation for c in cameras])
    t = np.stack([c.translation for c in cameras])
    size = np.array([[c.width or 2 * c.cx, c.height or 2 * c.cy] for c in cameras], dtype=np.float64)
    return K, R, t, size


def visibility(cameras: list[CalibratedCamera], points: np.ndarray) -> np.ndarray:
    """(C, N) bool: camera c sees point n (in front of it, inside its image; pinhole)."""
    K, R, t, size = _pinhole(cameras)
    out = np.zeros((len(cameras), len(points)), dtype=bool)
    for i in range(len(cameras)):
        p = points @ R[i].T + t[i]
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = K[i, 0, 0] * p[:, 0] / z + K[i, 0, 2]
            v = K[i, 1, 1] * p[:, 1] / z + K[i, 1, 2]
            out[i] = (z > 0) & (u >= 0) & (v >= 0) & (u <= size[i, 0]) & (v <= size[i, 1])
    return out


def _counts(cameras: list[CalibratedCamera], points: np.ndarray) -> np.ndarray:
    """Cameras seeing each point, counted only where two of them see it from directions that differ by the
    minimum triangulation angle (else 1: one viewpoint, however many cameras sit there)."""
    seen = visibility(cameras, points)
    count = seen.sum(axis=0)
    centres = np.stack([c.center for c in cameras])
    widths = np.array([c.width or 2 * c.cx for c in cameras], dtype=np.float64)
    focal = np.array([0.5 * (c.fx + c.fy) for c in cameras])
    min_angle = float(np.min(MIN_DISPARITY_SHARE * widths / focal))
    # the spread of viewing directions: the largest angle between any seeing camera's ray and the first's
    first = np.argmax(seen, axis=0)
    ref = points - centres[first]
    ref /= np.maximum(np.linalg.norm(ref, axis=1, keepdims=True), 1e-300)
    spread = np.zeros(len(points))
    for i in range(len(cameras)):
        d = points - centres[i]
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        ang = np.arccos(np.clip(np.sum(d * ref, axis=1), -1.0, 1.0))
        spread = np.where(seen[i], np.maximum(spread, ang), spread)
    return np.where(spread >= min_angle, count, np.minimum(count, 1))


def _ray_samples(cameras: list[CalibratedCamera]) -> np.ndarray:
    """Points along rays through a grid of every camera's pixels, log-spaced in depth from a tenth of the
    nearest other camera's distance to where the farthest one's disparity fades out."""
    centres = np.stack([c.center for c in cameras])
    dist = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    per_side = max(4, min(RAYS_PER_SIDE, int(math.sqrt(MAX_FIRST_PASS_POINTS / (len(cameras) ** 2 * DEPTH_SAMPLES)) + 1)))
    out = []
    for i, cam in enumerate(cameras):
        others = dist[i][np.arange(len(cameras)) != i]
        spaced = others[others > 0]
        if spaced.size == 0:
            continue
        width = cam.width or 2 * cam.cx
        height = cam.height or 2 * cam.cy
        far = 0.5 * (cam.fx + cam.fy) * spaced.max() / (MIN_DISPARITY_SHARE * width)
        near = min(0.1 * spaced.min(), 1e-3 * far)
        u = (np.arange(per_side) + 0.5) / per_side
        px, py = np.meshgrid(u * width, u * height)
        rays = np.stack([(px.ravel() - cam.cx) / cam.fx, (py.ravel() - cam.cy) / cam.fy, np.ones(px.size)], axis=1)
        depths = np.geomspace(near, far, DEPTH_SAMPLES)
        pc = (rays[None] * depths[:, None, None]).reshape(-1, 3)
        out.append((pc - cam.translation) @ cam.rotation)  # camera -> world
    return np.concatenate(out) if out else np.zeros((0, 3))


def _grid(lo: np.ndarray, hi: np.ndarray, n: int = GRID) -> tuple[np.ndarray, np.ndarray]:
    cell = (hi - lo) / n
    axes = [lo[k] + (np.arange(n) + 0.5) * cell[k] for k in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3), cell


def frustum_volume(cameras: list[CalibratedCamera]) -> WorkingVolume | None:
    """The working volume of ``cameras`` (see the module's notes); None when no two of them see one point."""
    if len(cameras) < 2:
        return None
    points = _ray_samples(cameras)
    if len(points) == 0:
        return None
    count = _counts(cameras, points)
    if count.max() < 2:
        return None
    k = max(2, math.ceil(VIEW_SHARE * count.max()))
    kept = points[count >= k]
    lo, hi = kept.min(axis=0), kept.max(axis=0)
    for _ in range(3):  # the first box comes from sparse rays; regular grids tighten it
        pad = np.maximum(0.05 * (hi - lo), 1e-6 * np.abs(hi).max())
        grid, cell = _grid(lo - pad, hi + pad)
        count = _counts(cameras, grid)
        if count.max() < k:  # the grid fell between the few points the rays found: keep the ray box
            break
        inside = grid[count >= k]
        lo, hi = inside.min(axis=0) - cell / 2, inside.max(axis=0) + cell / 2
    grid, cell = _grid(lo, hi)
    count = _counts(cameras, grid)
    if (count >= k).sum() == 0:
        return WorkingVolume(kept, (hi - lo) / GRID, int(k), "frusta")
    return WorkingVolume(grid[count >= k], cell, int(k), "frusta")


def box_volume(lo, hi) -> WorkingVolume:
    """A volume the user gives as a box (world mm)."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    grid, cell = _grid(lo, hi)
    return WorkingVolume(grid, cell, 0, "box")


def ball_volume(volume: WorkingVolume, radius_mm: float) -> WorkingVolume:
    """``volume`` cut to a ball of ``radius_mm`` around its centre (the --working-radius of validate-rig)."""
    centre = volume.centre
    lo, hi = centre - radius_mm, centre + radius_mm
    grid, cell = _grid(lo, hi)
    return WorkingVolume(grid[np.linalg.norm(grid - centre, axis=1) <= radius_mm], cell, volume.min_views,
                         volume.source)


def depth_range(camera: CalibratedCamera, volume: WorkingVolume) -> tuple[float, float] | None:
    """(near, far) mm along ``camera``'s optical axis of the part of ``volume`` it sees, widened by a sample
    spacing each way; None when it sees none of it."""
    seen = visibility([camera], volume.samples)[0]
    if not seen.any():
        return None
    z = camera.world_to_camera(volume.samples[seen])[:, 2]
    pad = float(np.linalg.norm(volume.cell_mm))
    near = max(float(z.min()) - pad, 1e-3 * float(z.max()))
    return near, float(z.max()) + pad
