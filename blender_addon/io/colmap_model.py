"""A COLMAP model (pycolmap 4 binary or COLMAP 3.x/4.x text) as plain camera views, checked first."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import colmap_files
from ..errors import ReconstructionError
from .image_names import parse_image_name
from .workspace import WorkspaceInfo

PINHOLE_MODELS = {"SIMPLE_PINHOLE", "PINHOLE"}


@dataclass(frozen=True)
class CameraView:
    """One posed image: intrinsics (pixels), pose cam_from_world (model units) and where it groups."""

    image_name: str
    camera_name: str
    camera_id: int
    model: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    rotation: np.ndarray  # (3,3) cam_from_world
    translation: np.ndarray  # (3,) cam_from_world, model units (mm for the bridge)
    rig: str  # grouping key, "" when the model has no multi-camera rig
    frame: str  # grouping key, "" when nothing says which instant an image belongs to
    image_path: Path | None
    role: str = ""  # "stereo" | "texture" from workspace.json or the image name, "" when neither says

    @property
    def is_pinhole(self) -> bool:
        return self.model in PINHOLE_MODELS


@dataclass
class ModelViews:
    folder: Path
    views: list[CameraView]
    warnings: list[str]


def read_views(model_dir: str | Path, image_dir: str | Path | None = None,
               workspace: WorkspaceInfo | None = None) -> ModelViews:
    """Check and read the model in `model_dir`.

    image_dir: where the images live (None: not looked up). workspace: the bridge's workspace.json,
    which says each image's frame, camera and role; images it does not list are named by
    :func:`.image_names.parse_image_name`.
    """
    names = workspace.image_names() if workspace is not None else {}
    roles = workspace.roles if workspace is not None else {}
    model_dir = Path(model_dir)
    summary = colmap_files.check_model(model_dir)
    import pycolmap

    try:
        reconstruction = pycolmap.Reconstruction(str(model_dir))
    except Exception as error:  # pycolmap raises ValueError, IndexError, MemoryError, RuntimeError
        suspect = model_dir / f"points3D.{summary.kind}"
        raise ReconstructionError(suspect, f"COLMAP could not read the model after cameras, images, rigs and frames "
                                  f"checked out (a corrupt points file?): {error}") from None
    multi_rigs = {rig_id for rig_id, rig in reconstruction.rigs.items() if rig.num_sensors() > 1}
    views, warnings, unposed = [], [], []
    for image_id in sorted(reconstruction.images):
        image = reconstruction.images[image_id]
        if not image.has_pose:
            unposed.append(image.name)
            continue
        camera = reconstruction.cameras[image.camera_id]
        pose = image.cam_from_world()
        parsed = parse_image_name(image.name)
        frame, camera_name = names.get(image.name, (parsed.frame, parsed.camera))
        rig = ""
        if image.frame_id in reconstruction.frames:
            rig_id = reconstruction.frames[image.frame_id].rig_id
            if rig_id in multi_rigs:
                rig = str(rig_id)
                frame = frame or str(image.frame_id)
        path = None
        if image_dir is not None:
            path = Path(image_dir) / image.name
        views.append(CameraView(
            image_name=image.name, camera_name=camera_name, camera_id=int(image.camera_id),
            model=camera.model.name, width=int(camera.width), height=int(camera.height),
            fx=float(camera.focal_length_x), fy=float(camera.focal_length_y),
            cx=float(camera.principal_point_x), cy=float(camera.principal_point_y),
            rotation=np.array(pose.rotation.matrix(), np.float64), translation=np.array(pose.translation, np.float64),
            rig=rig, frame=frame, image_path=path, role=roles.get(camera_name) or parsed.role or ""))
    if unposed:
        warnings.append(f"{model_dir}: {len(unposed)} image(s) without a pose skipped ({', '.join(unposed[:5])})")
    if not views:
        raise ReconstructionError(model_dir / f"images.{summary.kind}", "no posed image: expected at least one "
                                  "registered image to make a camera from")
    distorted = sorted({v.camera_name for v in views if not v.is_pinhole})
    if distorted:
        warnings.append(f"{model_dir}: cameras {', '.join(distorted)} have lens distortion, which Blender cameras "
                        "cannot show; import the undistorted dense workspace for exact overlays")
    return ModelViews(model_dir, views, warnings)


def missing_images(views: list[CameraView]) -> list[Path]:
    return [v.image_path for v in views if v.image_path is not None and not v.image_path.is_file()]
