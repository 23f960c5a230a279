"""What an import will create, worked out and checked completely before Blender is touched.

Input kinds: the bridge's output folder (manifest.json), a COLMAP dense workspace (images/ and
sparse/), or a bare sparse model folder (cameras/images/points3D, .bin or .txt).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import camera_math, colmap_files, ply
from .colmap_model import CameraView, missing_images, read_views
from ..errors import ReconstructionError
from .manifest import UNITS, read_manifest
from .workspace import WorkspaceInfo, read_workspace_info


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
        info = read_workspace_info(path)
        frames = _group(_workspace_views(path, warnings, info=info))
        if info is not None:
            roles, unit_mm = dict(info.roles), info.mm_per_unit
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


@dataclass(frozen=True)
class PhotoSource:
    """Where the undistorted photos of an imported reconstruction are (for the bake and the export).

    workspace: the dense workspace (a PINHOLE model in sparse/, the photos in images/). A bridge
    output folder has one workspace per frame, so ``camera_frame`` (the frame filter for the
    workspace's images) is None there and the import's frame elsewhere. roles and up come from
    the manifest (None: not recorded; the workspace's roles then apply)."""

    source: Path
    workspace: Path
    frame: str | None
    camera_frame: str | None
    roles: dict[str, str] | None
    up: tuple[float, float, float] | None
    mm_per_unit: float


def photo_source(source: str | Path, frame: str | None = None) -> PhotoSource:
    """The photos of the reconstruction an import read from ``source`` (what :func:`detect` accepts),
    for its ``frame`` (the frame key the import recorded, None for none). Raises ReconstructionError
    when there are none to bake from."""
    kind, path = detect(source)
    if kind == "output":
        manifest = read_manifest(path)
        entry = next((f for f in manifest.frames if f.name == frame), None)
        if entry is None and len(manifest.frames) == 1:
            entry = manifest.frames[0]
        if entry is None:
            raise ReconstructionError(path, f"no frame named {frame!r}", field="frames")
        photos = PhotoSource(source=path, workspace=entry.workspace, frame=entry.name if frame else None,
                             camera_frame=None, roles=dict(manifest.roles), up=manifest.up,
                             mm_per_unit=UNITS[manifest.units])
    else:
        if kind == "workspace":
            workspace = path
        elif path.name == "sparse" and (path.parent / "images").is_dir():
            workspace = path.parent
        else:
            raise ReconstructionError(path, "a bare sparse model has no undistorted photos to bake from: import the "
                                            "dense workspace or the bridge's output folder")
        info = read_workspace_info(workspace)
        photos = PhotoSource(source=path, workspace=workspace, frame=frame, camera_frame=frame, roles=None, up=None,
                             mm_per_unit=info.mm_per_unit if info is not None else 1.0)
    if not (photos.workspace / "images").is_dir():
        raise ReconstructionError(photos.workspace, "no images/ folder: the texture photos are missing")
    return photos


def _workspace_views(workspace: Path, warnings: list[str], frame: str | None = None, *,
                     info: WorkspaceInfo | None = None) -> list[CameraView]:
    """Views of a dense workspace (sparse/ + images/), named from workspace.json (``info``, read
    here when not given) when present."""
    model = read_views(workspace / "sparse", workspace / "images", info or read_workspace_info(workspace))
    warnings += model.warnings
    if frame is None:
        return model.views
    return [replace(v, frame=frame) for v in model.views]


def _group(views: list[CameraView]) -> list[FramePlan]:
    keys = sorted({v.frame for v in views})
    return [FramePlan(key, [v for v in views if v.frame == key]) for key in keys]
