"""``WORKSPACE/workspace.json``: what a COLMAP dense workspace cannot say itself (format version 1).

The add-on reads it (roles, which frame and camera each image is); seed-and-grow reads the pairs.
Fields, in the order written:

    format          "colmap-bridge-workspace"
    version         1
    bridge_version  colmap-bridge version that wrote it
    units           "mm"
    capture         the capture folder it was imported from (absolute)
    frames          {frame key: {camera: image name}}  image names as in images/ and the sparse model
    roles           {camera: "stereo" | "texture"}
    pairs           [[reference, source], ...]  the stereo pairs (camera names), any orientation: the
                    reference's partner lies towards its image +x or +y (rig/model.py StereoPair)
    texture_images  [image name, ...]  the images of texture cameras
    cameras         {camera: {"camera_id", "model", "max_residual_px"}}  the COLMAP camera fitted per rig camera
    sparse          {"num_points3D", "median_reprojection_px"}
    rig_report      the rig validation report (as ``RigReport.to_dict``)

Optional (written only when known; absent = not known, readers fall back to the sparse points
and the full image):

    depth_ranges    {image name: [near, far]}  mm along the optical axis, where the subject can be
    working_volume  {"centre": [x, y, z], "radius_mm": r}  world mm, the sphere the subject stays in
    masks           {image name: mask file}  relative to the workspace; non-zero = subject (silhouette)
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from .. import atomic
from ..errors import WorkspaceError

FILE = "workspace.json"
FORMAT = "colmap-bridge-workspace"
VERSION = 1
ROLES = ("stereo", "texture")


@dataclass(frozen=True)
class WorkingVolume:
    centre: tuple[float, float, float]
    radius_mm: float


@dataclass(frozen=True, kw_only=True)
class WorkspaceMeta:
    frames: dict[str, dict[str, str]]
    roles: dict[str, str]
    pairs: list[tuple[str, str]]
    texture_images: list[str] = field(default_factory=list)
    cameras: dict[str, dict] = field(default_factory=dict)
    sparse: dict = field(default_factory=dict)
    rig_report: dict = field(default_factory=dict)
    capture: str = ""
    bridge_version: str = ""
    units: str = "mm"
    depth_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    working_volume: WorkingVolume | None = None
    masks: dict[str, str] = field(default_factory=dict)

    def image_index(self) -> dict[str, tuple[str, str]]:
        """Image name -> (frame key, camera)."""
        return {name: (frame, cam) for frame, images in self.frames.items() for cam, name in images.items()}

    def to_dict(self) -> dict:
        doc = {"format": FORMAT, "version": VERSION, "bridge_version": self.bridge_version, "units": self.units,
               "capture": self.capture, "frames": self.frames, "roles": self.roles,
               "pairs": [list(p) for p in self.pairs], "texture_images": self.texture_images,
               "cameras": self.cameras, "sparse": self.sparse, "rig_report": self.rig_report}
        if self.depth_ranges:
            doc["depth_ranges"] = {k: list(v) for k, v in self.depth_ranges.items()}
        if self.working_volume is not None:
            doc["working_volume"] = {"centre": list(self.working_volume.centre),
                                     "radius_mm": self.working_volume.radius_mm}
        if self.masks:
            doc["masks"] = self.masks
        return doc


def write_workspace_meta(workspace: str | Path, meta: WorkspaceMeta) -> Path:
    return atomic.write_text(Path(workspace) / FILE, json.dumps(meta.to_dict(), indent=2) + "\n")


def read_workspace_meta(workspace: str | Path) -> WorkspaceMeta:
    """Read and check ``workspace/workspace.json``; a WorkspaceError names the field that is wrong."""
    path = Path(workspace) / FILE
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise WorkspaceError("not a colmap-bridge workspace (no workspace.json; import it with import-rig)",
                             file=path) from None
    except (OSError, ValueError) as e:
        raise WorkspaceError(f"not a colmap-bridge workspace ({e})", file=path) from None

    def bad(key: str, expected: str):
        return WorkspaceError(f"expected {expected}, got {json.dumps(doc.get(key))[:80]}", file=path, field=key)

    if not isinstance(doc, dict):
        raise WorkspaceError("expected a JSON object", file=path)
    if doc.get("format", FORMAT) != FORMAT:
        raise bad("format", repr(FORMAT))
    if not isinstance(doc.get("version", VERSION), int) or not 1 <= doc.get("version", VERSION) <= VERSION:
        raise bad("version", f"a version up to {VERSION}")
    for key in ("frames", "pairs"):
        if key not in doc:
            raise WorkspaceError("missing", file=path, field=key)
    frames = doc["frames"]
    if not isinstance(frames, dict) or not all(isinstance(v, dict) and all(isinstance(c, str) and isinstance(n, str)
                                                                           for c, n in v.items())
                                               for v in frames.values()):
        raise bad("frames", "an object frame -> {camera: image name}")
    names = [n for images in frames.values() for n in images.values()]
    if len(set(names)) != len(names):
        raise bad("frames", "each image in one frame and camera only")
    roles = doc.get("roles", {})
    if not isinstance(roles, dict) or not all(r in ROLES for r in roles.values()):
        raise bad("roles", f"an object camera -> one of {', '.join(ROLES)}")
    pairs = doc["pairs"]
    if not isinstance(pairs, list) or not all(isinstance(p, list) and len(p) == 2 and all(isinstance(c, str) for c in p)
                                              for p in pairs):
        raise bad("pairs", "a list of [reference, source] camera names")
    cameras_in_frames = {c for images in frames.values() for c in images}
    unknown = [c for p in pairs for c in p if cameras_in_frames and c not in cameras_in_frames]
    if unknown:
        raise WorkspaceError(f"pair camera {unknown[0]!r} has no image in any frame", file=path, field="pairs")
    depth_ranges = doc.get("depth_ranges", {})
    if not isinstance(depth_ranges, dict) or not all(
            isinstance(r, list) and len(r) == 2 and all(isinstance(x, (int, float)) for x in r) and 0 < r[0] < r[1]
            for r in depth_ranges.values()):
        raise bad("depth_ranges", "an object image -> [near, far] with 0 < near < far (mm)")
    volume = doc.get("working_volume")
    if volume is not None:
        ok = (isinstance(volume, dict) and isinstance(volume.get("centre"), list) and len(volume["centre"]) == 3
              and all(isinstance(x, (int, float)) and math.isfinite(x) for x in volume["centre"])
              and isinstance(volume.get("radius_mm"), (int, float)) and volume["radius_mm"] > 0)
        if not ok:
            raise bad("working_volume", '{"centre": [x, y, z], "radius_mm": r > 0}')
        volume = WorkingVolume(tuple(float(x) for x in volume["centre"]), float(volume["radius_mm"]))
    masks = doc.get("masks", {})
    if not isinstance(masks, dict) or not all(isinstance(v, str) for v in masks.values()):
        raise bad("masks", "an object image -> mask file (relative to the workspace)")
    return WorkspaceMeta(frames=frames, roles=roles, pairs=[tuple(p) for p in pairs],
                         texture_images=list(doc.get("texture_images", [])), cameras=doc.get("cameras", {}),
                         sparse=doc.get("sparse", {}), rig_report=doc.get("rig_report", {}),
                         capture=str(doc.get("capture", "")), bridge_version=str(doc.get("bridge_version", "")),
                         units=str(doc.get("units", "mm")),
                         depth_ranges={k: (float(v[0]), float(v[1])) for k, v in depth_ranges.items()},
                         working_volume=volume, masks=masks)
