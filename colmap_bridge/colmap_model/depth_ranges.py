"""Per-image depth ranges for the dense matchers, written to workspace.json at import.

An image's own sparse points give the tightest range when there are enough of them; a
textureless or dark subject yields few or none (SIFT finds nothing to match), so those images
take the part of the working volume (rig/volume.py: the cameras' frusta, or the user's box)
they see. A range the user gives (``--depth-range``) is every image's.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..rig.capture import Capture
from ..rig.volume import WorkingVolume, depth_range as volume_depth_range

# fewer sparse points than this say little about where an image's surface lies (percentiles of a handful)
MIN_SPARSE_POINTS = 10


@dataclass(frozen=True)
class DepthRanges:
    ranges: dict[str, tuple[float, float]]  # image name -> (near, far) mm
    source: dict[str, str]  # image name -> "sparse points", "working volume" or "given"
    missing: list[str]  # images neither sparse points nor the volume give a range for


def sparse_depth_range(z: np.ndarray) -> tuple[float, float] | None:
    """(near, far) from the depths of an image's sparse points: their 1st..99th percentile, widened by a
    quarter of that span and 2 % of the far depth (the points are the textured part of the surface only)."""
    if len(z) < MIN_SPARSE_POINTS:
        return None
    lo, hi = np.percentile(z, [1, 99])
    margin = 0.25 * (hi - lo) + 0.02 * hi
    return max(float(lo - margin), 1e-3), float(hi + margin)


def image_depth_ranges(capture: Capture, reconstruction, volume: WorkingVolume | None,
                       given: tuple[float, float] | None = None) -> DepthRanges:
    """Depth ranges of every image of the capture's frames (stereo and texture)."""
    rig = capture.rig
    by_name = {im.name: im for im in reconstruction.images.values()}
    ranges, source, missing = {}, {}, []
    for frame in capture.frames:
        for cam in rig.cameras:
            name = capture.image_name(frame.images[cam.name])
            if given is not None:
                ranges[name], source[name] = (float(given[0]), float(given[1])), "given"
                continue
            im = by_name.get(name)
            xyz = (np.array([reconstruction.points3D[p.point3D_id].xyz for p in im.points2D if p.has_point3D()])
                   if im is not None else np.zeros((0, 3)))
            z = cam.world_to_camera(xyz)[:, 2] if len(xyz) else np.zeros(0)
            r = sparse_depth_range(z[z > 0])
            if r is not None:
                ranges[name], source[name] = r, "sparse points"
            elif volume is not None and (r := volume_depth_range(cam, volume)) is not None:
                ranges[name], source[name] = r, "working volume"
            else:
                missing.append(name)
    return DepthRanges(ranges, source, missing)


def check_range_and_box(options) -> None:
    """``options.depth_range`` (near, far) with 0 < near < far, and ``options.bbox`` (xmin, ymin, zmin, xmax,
    ymax, zmax) with each min below its max; None is automatic."""
    from ..validation import require

    r, box = options.depth_range, options.bbox
    if r is not None:
        require(len(r) == 2 and 0 < r[0] < r[1], "depth_range", "(near, far) mm with 0 < near < far", r)
    if box is not None:
        require(len(box) == 6 and all(box[i] < box[i + 3] for i in range(3)), "bbox",
                "(xmin, ymin, zmin, xmax, ymax, zmax) mm, each min below its max", box)
