"""The volume stages on a dense workspace: its views as pinhole cameras, its images' silhouettes,
the hull of a frame, and the per-pixel depth bounds the matchers can read.

Depth bounds are written beside the matchers' maps as ``stereo/depth_bounds_maps/<image>.hull.bin``:
two channels (near, far) in mm at the size the image is matched at (``max_image_size``), in the
dense maps' pixel convention; 0 where the pixel's ray misses the hull.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..errors import WorkspaceError
from ..workspace import DenseWorkspace
from .cameras import PinholeCamera
from .hull import HullOptions, VisualHull, visual_hull
from .silhouettes import SilhouetteOptions, mask_path, read_mask, threshold_silhouette

BOUNDS_KIND = "hull"
BOUNDS_WHAT = "depth_bounds"


def pinhole(view) -> PinholeCamera:
    """A workspace :class:`~colmap_bridge.workspace.View` as a pinhole camera (COLMAP's pixel convention)."""
    return PinholeCamera(K=view.K, R=view.R, t=view.t, width=view.width, height=view.height, name=view.name)


def read_image(ws: DenseWorkspace, name: str) -> np.ndarray:
    path = ws.image_path(name)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise WorkspaceError("cannot be read as an image", file=path)
    return img


def workspace_silhouettes(ws: DenseWorkspace, names: list[str], options: SilhouetteOptions = SilhouetteOptions()
                          ) -> dict[str, np.ndarray | None]:
    """Silhouettes of the workspace's (undistorted) images. ``masks`` reads ``options.mask_dir`` in
    COLMAP's convention, or else the masks workspace.json names."""
    if options.source != "masks" or options.mask_dir:  # masks without a folder: workspace.json's
        options.validate()
    out: dict[str, np.ndarray | None] = {}
    for name in names:
        if options.source == "none":
            out[name] = None
            continue
        view = ws.view(name)
        if options.source == "masks":
            path = mask_path(options.mask_dir, name) if options.mask_dir else ws.mask_path(name)
            out[name] = read_mask(path, (view.height, view.width)) if path is not None and path.is_file() else None
        else:
            out[name] = threshold_silhouette(read_image(ws, name), options)
    return out


def working_box(ws: DenseWorkspace, margin: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The sparse points' box grown by ``margin`` of its size on every side: the hull finds the subject
    inside it, so it need only be generous."""
    rec = ws.reconstruction
    pts = np.array([p.xyz for p in rec.points3D.values()])
    if len(pts) < 4:
        # a textureless subject gives no sparse points: the rig's working volume (where the stereo
        # cameras' views meet, from the rig report) bounds it instead
        meta = ws.meta if ws.has_meta else None
        volume = meta.working_volume if meta is not None else None
        report = (meta.rig_report or {}).get("working_volume") if meta is not None else None
        if volume is not None:
            centre, radius = np.asarray(volume.centre, dtype=np.float64), volume.radius_mm
        elif report and report.get("radius_mm"):
            centre, radius = np.asarray(report["centre_mm"], dtype=np.float64), float(report["radius_mm"])
        else:
            raise WorkspaceError("too few sparse points to bound the hull, and the workspace has no working volume",
                                 file=ws.path / "sparse")
        return centre - (1 + 2 * margin) * radius, centre + (1 + 2 * margin) * radius
    lo, hi = np.percentile(pts, 1, axis=0), np.percentile(pts, 99, axis=0)
    size = hi - lo
    return lo - margin * size, hi + margin * size


def workspace_hull(ws: DenseWorkspace, names: list[str] | None = None, *,
                   silhouettes: SilhouetteOptions = SilhouetteOptions(), options: HullOptions = HullOptions(),
                   box: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[VisualHull, dict]:
    """The visual hull of images ``names`` (default: every stereo image) and their silhouettes."""
    names = list(names) if names is not None else list(ws.stereo_images)
    sils = workspace_silhouettes(ws, names, silhouettes)
    cams = [pinhole(ws.view(n)) for n in names]
    lo, hi = box if box is not None else working_box(ws)
    return visual_hull(cams, [sils[n] for n in names], lo, hi, options), sils


def write_depth_bounds(ws: DenseWorkspace, hull: VisualHull, names: list[str], max_image_size: int | None = None,
                       tolerance_mm: float | None = None) -> list[Path]:
    """Per-pixel (near, far) of each image's rays through the dilated hull, at the matching size."""
    out = []
    for name in names:
        view = ws.matching_view(name, max_image_size)
        near, far = hull.depth_ranges(pinhole(view), tolerance_mm, pixel_offset=0.0)
        out.append(ws.write_map(name, BOUNDS_KIND, np.dstack([near, far]).astype(np.float32), what=BOUNDS_WHAT))
    return out


def read_depth_bounds(ws: DenseWorkspace, name: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(near, far) maps written by :func:`write_depth_bounds`, or None when there are none."""
    path = ws.map_path(name, BOUNDS_KIND, BOUNDS_WHAT)
    if not path.is_file():
        return None
    m = ws.read_map(name, BOUNDS_KIND, BOUNDS_WHAT)
    return m[..., 0], m[..., 1]
