"""What an import will create, worked out and checked completely before Blender is touched.

Input kinds: the bridge's output folder (manifest.json), a COLMAP dense workspace (images/ and
sparse/), or a bare sparse model folder (cameras/images/points3D, .bin or .txt).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import camera_math, colmap_files, ply
from .colmap_model import CameraView, missing_images, read_views
from ..errors import ReconstructionError
from .manifest import UNITS, read_manifest


@dataclass(kw_only=True)
class ImportOptions:
    """Import settings; the operator, the CLI and Python callers fill the same object."""

    scale: float = 0.001  # scene units per model unit: 0.001 turns the bridge's millimetres into metres
    z_up: bool = True  # rotate so the rig's up is +Z (manifest 'up', else derived from the cameras)
    cameras: bool = True
    background_images: bool = True
    image_planes: bool = False
    image_plane_depth: float = 1000.0  # model units (mm) in front of each camera
    points: bool = True
    mesh: bool = True
    point_radius: float = 0.5  # model units (mm)

    def __post_init__(self):
        if not self.scale > 0:
            raise ValueError(f"{self.scale=} but expected a positive scale")


@dataclass
class FramePlan:
    name: str
    views: list[CameraView]
    fused: Path | None = None
    mesh: Path | None = None
    report: Path | None = None


@dataclass
class ImportPlan:
    source: Path
    kind: str  # "output" | "workspace" | "model"
    name: str
    frames: list[FramePlan]
    world_rotation: np.ndarray  # (3,3) Blender world from model world (no scale)
    scale: float
    roles: dict[str, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def views(self) -> list[CameraView]:
        return [v for f in self.frames for v in f.views]


def detect(path: str | Path) -> tuple[str, Path]:
    """(kind, resolved path) of an import source; raises ReconstructionError for anything else."""
    path = Path(path).expanduser()
    if path.is_file() and path.name == "manifest.json":
        return "output", path
    if not path.exists():
        raise ReconstructionError(path, "does not exist: expected the bridge's output folder (manifest.json), "
                                        "a COLMAP dense workspace or a sparse model folder")
    if path.is_file():
        path = path.parent  # a file inside a model folder, e.g. cameras.bin
    if (path / "manifest.json").is_file():
        return "output", path / "manifest.json"
    if colmap_files.find_model_kind(path / "sparse") or (path / "sparse").is_dir() and (path / "images").is_dir():
        return "workspace", path
    if colmap_files.find_model_kind(path) or any((path / f"{n}.{k}").exists() for n in colmap_files.MODEL_FILES
                                                 for k in ("bin", "txt")):
        return "model", path
    raise ReconstructionError(path, "not a reconstruction: expected manifest.json, a dense workspace "
                                    "(images/ and sparse/) or COLMAP model files (cameras, images, points3D)")


def plan_import(path: str | Path, options: ImportOptions | None = None) -> ImportPlan:
    """Read and check everything an import needs; raises ReconstructionError on the first fault."""
    options = options or ImportOptions()
    kind, path = detect(path)
    warnings: list[str] = []
    roles: dict[str, str] = {}
    up = None
    unit_mm = 1.0
    if kind == "output":
        manifest = read_manifest(path)
        roles, unit_mm = dict(manifest.roles), UNITS[manifest.units]
        up = None if manifest.up is None else np.array(manifest.up, np.float64)
        frames = []
        for entry in manifest.frames:
            views = _workspace_views(entry.workspace, warnings, frame=entry.name)
            frames.append(FramePlan(entry.name, views,
                                    fused=entry.fused if options.points else None,
                                    mesh=entry.mesh if options.mesh else None, report=entry.report))
            if frames[-1].fused:
                ply.check_points(frames[-1].fused)
            if frames[-1].mesh:
                ply.check_mesh(frames[-1].mesh)
        name = path.parent.name
    elif kind == "workspace":
        frames = _group(_workspace_views(path, warnings))
        info = _workspace_info(path)
        roles = dict(info.get("roles", {}))
        unit_mm = UNITS.get(info.get("units", "mm"), 1.0)
        name = path.name
    else:
        image_dir = next((p / "images" for p in (path.parent, path.parent.parent) if (p / "images").is_dir()), None)
        model = read_views(path, image_dir)
        warnings += model.warnings
        if image_dir is None:
            warnings.append(f"{path}: no images/ folder beside the model; cameras have no background images")
        frames = _group(model.views)
        name = path.name if path.name not in ("sparse", "0") else path.parent.name

    missing = missing_images([v for f in frames for v in f.views])
    if missing:
        warnings.append(f"{len(missing)} image(s) not found (cameras get no background): "
                        + ", ".join(str(p) for p in missing[:3]))
    rotations = np.stack([v.rotation for f in frames for v in f.views])
    world_rotation = np.eye(3)
    if options.z_up:
        up = camera_math.up_from_cameras(rotations) if up is None else up
        world_rotation = camera_math.zup_rotation(up, camera_math.viewing_direction(rotations))
    # The bridge writes millimetres; a model in metres gets 1000x the scale to end up in the same units.
    return ImportPlan(source=path, kind=kind, name=name or "COLMAP", frames=frames, world_rotation=world_rotation,
                      scale=options.scale * unit_mm, roles=roles, warnings=warnings)


def _workspace_info(workspace: Path) -> dict:
    path = workspace / "workspace.json"
    if not path.is_file():
        return {}
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ReconstructionError(path, f"not readable as JSON: {error}") from None
    return info if isinstance(info, dict) else {}


def _workspace_views(workspace: Path, warnings: list[str], frame: str | None = None) -> list[CameraView]:
    """Views of a dense workspace (sparse/ + images/), named from workspace.json when present."""
    sparse = workspace / "sparse"
    names = {}
    frames = _workspace_info(workspace).get("frames", {})
    if isinstance(frames, dict):
        for key, cameras in frames.items():
            if isinstance(cameras, dict):
                names.update({str(image): (str(key), str(camera)) for camera, image in cameras.items()})
    model = read_views(sparse, workspace / "images", names)
    warnings += model.warnings
    views = model.views
    if frame is not None:
        views = [_with_frame(v, frame) for v in views]
    return views


def _with_frame(view: CameraView, frame: str) -> CameraView:
    from dataclasses import replace

    return replace(view, frame=frame)


def _group(views: list[CameraView]) -> list[FramePlan]:
    keys = sorted({v.frame for v in views})
    return [FramePlan(key, [v for v in views if v.frame == key]) for key in keys]
