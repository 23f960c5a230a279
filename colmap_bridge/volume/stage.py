"""The ``hull`` stage of a frame, and what the later stages take from it.

The stage writes, inside the dense workspace (so a matcher handed only the workspace finds them):

- ``hull/silhouettes/<image>.png``: each image's silhouette in the workspace's undistorted frame,
  COLMAP's mask convention (0 = background); images without one have no file;
- ``hull/hull.json``: the working box, voxel size, tolerance, silhouette source and per image
  whether it had a silhouette and whether the border cut it;
- ``stereo/depth_bounds_maps/<image>.hull.bin`` when depth bounds are on (see :mod:`.workspace`);

and ``hull.ply`` (the hull's watertight mesh) beside the frame's other results. The hull itself is
rebuilt from those files where a later stage needs it (:func:`load_workspace_hull`): the same
cameras, silhouettes and box give the same field.

Silhouettes ``auto`` (the default) takes the masks a user gave (``mask_dir``) or workspace.json
names; without masks it thresholds a dark backdrop, but only in images where most of the frame's
rim is dark: an image whose rim is mostly bright shows no backdrop to threshold, and it gets no
silhouette (it carves nothing) instead of a wrong one.
"""
from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from .. import atomic
from ..errors import WorkspaceError
from ..validation import at_least, check_fields, positive, require
from ..workspace import DenseWorkspace
from .hull import HullOptions, VisualHull, visual_hull
from .silhouettes import (SilhouetteOptions, backdrop_threshold, brightness, mask_path, read_mask,
                          threshold_silhouette, touches_border)
from .uses import points_in_hull, write_hull_mesh
from .workspace import BOUNDS_WHAT, pinhole, read_image, working_box, write_depth_bounds

HULL_DIR = "hull"
SILHOUETTE_DIR = "silhouettes"
RECORD = "hull.json"
MESH = "hull.ply"
SOURCES = ("auto", "threshold", "masks", "none")
# in "auto", an image is thresholded only when at least this share of its rim is below the backdrop
# threshold: a backdrop surrounds the subject, and the subject may touch the rim on one side
AUTO_RIM_SHARE = 0.5


@dataclass(frozen=True, kw_only=True)
class HullStageOptions:
    silhouettes: str = "auto"  # auto | threshold | masks | none (no hull stage)
    mask_dir: str | None = None  # COLMAP mask convention, for the capture's (distorted) images
    threshold: float | None = None  # backdrop threshold 0..1; None: from each image's histogram
    dilate_px: int = 10
    erode_px: int = 7
    voxel_mm: float | None = None  # None: four pixel footprints (volume.hull)
    tolerance_mm: float | None = None  # dilation for every use; None: two voxels
    min_views: int = 2
    # what the hull is used for, each on its own
    bound_depths: bool = True  # per-pixel depth range of the matchers
    filter_points: bool = True  # drop fused points outside the dilated hull
    trim_mesh: bool = True  # drop mesh faces outside the dilated hull

    @property
    def enabled(self) -> bool:
        return self.silhouettes != "none"

    def validate(self) -> "HullStageOptions":
        check_fields(self)
        require(self.silhouettes in SOURCES, "silhouettes", f"one of {', '.join(SOURCES)}", self.silhouettes)
        require(self.silhouettes != "masks" or self.mask_dir is not None, "mask_dir",
                "a mask folder for silhouettes 'masks' (or silhouettes 'auto' to use workspace.json's)", self.mask_dir)
        require(self.threshold is None or 0.0 < self.threshold < 1.0, "threshold", "a value strictly between 0 and 1",
                self.threshold)
        at_least(self, 0, "dilate_px", "erode_px", "tolerance_mm")
        require(self.erode_px <= self.dilate_px, "erode_px", f"at most dilate_px ({self.dilate_px}): a silhouette "
                "must not shrink", self.erode_px)
        positive(self, "voxel_mm", "min_views")
        return self

    def silhouette_options(self, source: str) -> SilhouetteOptions:
        return SilhouetteOptions(source=source, threshold=self.threshold, dilate_px=self.dilate_px,
                                 erode_px=self.erode_px, mask_dir=self.mask_dir)

    def hull_options(self) -> HullOptions:
        return HullOptions(voxel_mm=self.voxel_mm, min_views=self.min_views, tolerance_mm=self.tolerance_mm)


# --- silhouettes in the workspace's frame ---------------------------------------------------------
def undistort_maps(calibrated, view) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(map_x, map_y) from the view's undistorted pixels into the calibrated camera's distorted image
    (cv2.remap's convention, integer = pixel centre), and (H, W) bool: pixels whose source lies in it."""
    u, v = np.meshgrid(np.arange(view.width) + 0.5, np.arange(view.height) + 0.5)
    kinv = np.linalg.inv(view.K)
    x = u * kinv[0, 0] + v * kinv[0, 1] + kinv[0, 2]
    y = v * kinv[1, 1] + kinv[1, 2]
    uv = calibrated.normalized_to_pixels(np.stack([x, y], axis=-1).reshape(-1, 2)).reshape(view.height, view.width, 2)
    inside = calibrated.in_image(uv)
    uv = uv.astype(np.float32) - 0.5
    return uv[..., 0].copy(), uv[..., 1].copy(), inside


def undistort_mask(mask: np.ndarray, maps) -> np.ndarray:
    """A capture-image mask resampled into the workspace's image the way the image was. Pixels whose
    source lies outside the capture's frame are unknown, so they count as subject (conservative), as
    does every pixel any subject pixel reaches in the bilinear resampling."""
    mx, my, inside = maps
    m = cv2.remap(mask.astype(np.float32), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=1.0)
    return (m > 0) | ~inside


def _rim(valid: np.ndarray) -> np.ndarray:
    """The outermost ring of the valid pixels (those next to the frame or to the unfilled corners)."""
    v = valid.astype(np.uint8)
    inner = cv2.erode(v, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return valid & (inner == 0)


def backdrop_visible(image: np.ndarray, options: HullStageOptions, valid: np.ndarray | None = None) -> bool:
    """True when most of the image's rim lies below its backdrop threshold (see module docstring)."""
    grey = brightness(image)
    valid = np.ones(grey.shape, bool) if valid is None else valid
    thr = options.threshold if options.threshold is not None else backdrop_threshold(grey[valid])
    rim = _rim(valid)
    return bool(rim.any() and np.mean(grey[rim] <= thr) >= AUTO_RIM_SHARE)


def frame_silhouettes(ws: DenseWorkspace, names: list[str], options: HullStageOptions, cameras: dict | None = None
                      ) -> tuple[dict[str, np.ndarray | None], str]:
    """Image name -> silhouette in the workspace's (undistorted) frame or None, and the source used.

    ``cameras``: rig camera name -> the capture's calibrated (distorted) camera; with it, user masks
    are undistorted like the images, and what the undistorted image shows of no capture pixel counts
    as subject. Without it (a plain COLMAP workspace) masks must already match the workspace images.
    """
    source = options.silhouettes
    has_ws_masks = any(ws.mask_path(n) is not None for n in names)
    if source == "auto":
        source = "masks" if (options.mask_dir or has_ws_masks) else "threshold"
    out: dict[str, np.ndarray | None] = {}
    for name in names:
        view = ws.view(name)
        cal = (cameras or {}).get(view.camera)
        maps = undistort_maps(cal, view) if cal is not None else None
        valid = maps[2] if maps is not None else None
        if source == "none":
            out[name] = None
        elif source == "masks":
            if options.mask_dir:  # the capture's images: undistorted as they were
                p = mask_path(options.mask_dir, name)
                if not p.is_file():
                    out[name] = None
                    continue
                shape = (cal.height, cal.width) if cal is not None else (view.height, view.width)
                m = read_mask(p, shape)
                out[name] = undistort_mask(m, maps) if maps is not None else m
            else:  # workspace.json's masks are the workspace's own
                p = ws.mask_path(name)
                out[name] = read_mask(p, (view.height, view.width)) if p is not None and p.is_file() else None
        else:
            image = read_image(ws, name)
            if options.silhouettes == "auto" and not backdrop_visible(image, options, valid):
                out[name] = None
                continue
            sil = threshold_silhouette(image, options.silhouette_options("threshold"))
            out[name] = sil | ~valid if valid is not None else sil
    return out, source


# --- the stage ---------------------------------------------------------------------------------------
def hull_dir(ws: DenseWorkspace) -> Path:
    return ws.path / HULL_DIR


def bounds_dir(ws: DenseWorkspace) -> Path:
    return ws.path / "stereo" / f"{BOUNDS_WHAT}_maps"


def stage_outputs(ws: DenseWorkspace, folder: Path) -> list[Path]:
    """Every file the stage wrote (for the stage runner's digests)."""
    out = [hull_dir(ws), bounds_dir(ws)]
    return out + ([folder / MESH] if (folder / MESH).is_file() else [])


def run_hull_stage(ws: DenseWorkspace, folder: Path, options: HullStageOptions, *, cameras: dict | None = None,
                   max_image_size: int | None = None) -> dict:
    """Silhouettes -> visual hull -> ``hull.ply`` and (if on) depth bounds. With fewer than two
    silhouettes there is no hull: the record says so and nothing else is written."""
    options.validate()
    names = list(ws.stereo_images)
    for stale in (hull_dir(ws), bounds_dir(ws), folder / MESH):
        if stale.is_dir():
            shutil.rmtree(stale)
        elif stale.is_file():
            stale.unlink()
    sils, source = frame_silhouettes(ws, names, options, cameras)
    have = [n for n in names if sils[n] is not None]
    record = {"source": source, "images": {n: {"silhouette": sils[n] is not None,
                                               "border_cut": bool(sils[n] is not None and touches_border(sils[n]))}
                                           for n in names}}
    stats = {"source": source, "silhouettes": len(have)}
    if len(have) >= 2:
        for n in have:
            _write_png(hull_dir(ws) / SILHOUETTE_DIR / f"{n}.png", sils[n])
        lo, hi = working_box(ws)
        hull = visual_hull([pinhole(ws.view(n)) for n in names], [sils[n] for n in names], lo, hi,
                           options.hull_options())
        record |= {"box_mm": [lo.tolist(), hi.tolist()], "voxel_mm": hull.voxel_mm, "tolerance_mm": hull.tolerance_mm}
        write_hull_mesh(folder / MESH, hull)
        blo, bhi = hull.bounds()
        stats |= {"voxel_mm": hull.voxel_mm, "tolerance_mm": hull.tolerance_mm, "hull_box_mm": [blo.tolist(), bhi.tolist()],
                  "border_cut": sum(v["border_cut"] for v in record["images"].values())}
        if options.bound_depths:
            write_depth_bounds(ws, hull, list(ws.sources), max_image_size)
    atomic.write_text(hull_dir(ws) / RECORD, json.dumps(record, indent=1) + "\n")
    return stats


def _write_png(path: Path, mask: np.ndarray) -> None:
    ok, data = cv2.imencode(".png", mask.astype(np.uint8) * 255)
    if not ok:
        raise WorkspaceError("cannot encode the silhouette", file=path)
    atomic.write_bytes(path, data.tobytes())


def read_record(ws: DenseWorkspace) -> dict | None:
    try:
        return json.loads((hull_dir(ws) / RECORD).read_text())
    except FileNotFoundError:
        return None


def saved_silhouette(ws: DenseWorkspace, name: str) -> np.ndarray | None:
    p = hull_dir(ws) / SILHOUETTE_DIR / f"{name}.png"
    if not p.is_file():
        return None
    view = ws.view(name)
    return read_mask(p, (view.height, view.width))


# The last hull loaded, keyed by what it was built from: cleanup and meshing both load the frame's hull
# in one run (each a second or more of building), and only query it (``contains``).
_LOADED: list = []


def _hull_files_key(ws: DenseWorkspace, options: HullStageOptions) -> tuple:
    """The workspace, the options and the identity (size, modification time, inode) of every file a
    loaded hull is built from: the stage's record and silhouettes and the workspace's cameras."""
    files = [p for d in (hull_dir(ws), ws.path / "sparse") if d.is_dir() for p in sorted(d.rglob("*")) if p.is_file()]
    return (str(ws.path.resolve()), options, tuple((str(p), st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino)
                                                   for p in files for st in [p.stat()]))


def load_workspace_hull(ws: DenseWorkspace, options: HullStageOptions = HullStageOptions()) -> VisualHull | None:
    """The hull the stage built (from its saved silhouettes and record), or None when it built none.
    Loading the same, unchanged files with the same options again returns the hull built the first time."""
    key = _hull_files_key(ws, options)
    if _LOADED and _LOADED[0] == key:
        return _LOADED[1]
    hull = _load_workspace_hull(ws, options)
    _LOADED[:] = [key, hull]
    return hull


def _load_workspace_hull(ws: DenseWorkspace, options: HullStageOptions) -> VisualHull | None:
    record = read_record(ws)
    if record is None or "box_mm" not in record:
        return None
    names = list(record["images"])
    lo, hi = (np.asarray(b) for b in record["box_mm"])
    hopts = replace(options.hull_options(), voxel_mm=record["voxel_mm"], tolerance_mm=record["tolerance_mm"])
    return visual_hull([pinhole(ws.view(n)) for n in names], [saved_silhouette(ws, n) for n in names], lo, hi, hopts)


# --- the uses ------------------------------------------------------------------------------------------
def filter_cloud(hull: VisualHull, cloud, tolerance_mm: float | None = None):
    """The fused cloud without the points outside the hull dilated by the tolerance; and statistics."""
    tol = hull.tolerance_mm if tolerance_mm is None else tolerance_mm
    keep = points_in_hull(hull, cloud.xyz, tol)
    return cloud.select(keep), {"outside_hull": int((~keep).sum()), "hull_tolerance_mm": tol}


def trim_mesh_file(hull: VisualHull, path: Path, tolerance_mm: float | None = None) -> dict:
    """Rewrite the mesh at ``path`` without the faces that leave the dilated hull, keeping the
    vertices' other properties (normals, colours)."""
    from ..meshio import read_ply, write_ply

    tol = hull.tolerance_mm if tolerance_mm is None else tolerance_mm
    ply = read_ply(path)
    v = ply["vertex"]
    verts = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)
    faces = ply["face"]["vertex_indices"].astype(np.int64)
    keep_v = hull.contains(verts, tol)
    kept = faces[keep_v[faces].all(axis=1)]
    if len(kept) == 0:
        raise WorkspaceError("the hull trims away the whole mesh (does the hull hold the subject?)", file=path)
    used = np.zeros(len(verts), bool)
    used[kept.ravel()] = True
    remap = np.cumsum(used) - 1
    props = {k: a[used] for k, a in v.items() if k not in ("x", "y", "z")}
    write_ply(path, verts[used], remap[kept], vertex_props=props, comments=("colmap-bridge mesh, mm",
                                                                          f"trimmed by the visual hull (+{tol:g} mm)"))
    return {"faces_outside_hull": int(len(faces) - len(kept))}
