"""A COLMAP model (pycolmap 4 binary or COLMAP 3.x/4.x text) as plain camera views, checked first."""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import colmap_files
from ..errors import ReconstructionError

PINHOLE_MODELS = {"SIMPLE_PINHOLE", "PINHOLE"}
# Image names like "frame_000/STEREO_1A_000.png": role prefix, camera name, frame number.
_RIG_NAME = re.compile(r"^(?:(?:STEREO|TEXTURE)_)(?P<camera>.+?)(?:_(?P<frame>\d+))?$")
_FRAME_FOLDER = re.compile(r"^frame_(?P<frame>.+)$")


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

    @property
    def is_pinhole(self) -> bool:
        return self.model in PINHOLE_MODELS


@dataclass
class ModelViews:
    folder: Path
    views: list[CameraView]
    warnings: list[str]


def read_views(model_dir: str | Path, image_dir: str | Path | None = None,
               names: dict[str, tuple[str, str]] | None = None) -> ModelViews:
    """Check and read the model in `model_dir`.

    image_dir: where the images live (None: not looked up). names: image name -> (frame, camera)
    from the bridge's workspace.json; other images are named from their file names.
    """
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
        frame, camera_name = _names(image.name, names)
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
            rig=rig, frame=frame, image_path=path))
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


def _names(image_name: str, names: dict[str, tuple[str, str]] | None) -> tuple[str, str]:
    """(frame key, camera name) of an image."""
    if names and image_name in names:
        return names[image_name]
    path = Path(image_name)
    frame = ""
    folder = _FRAME_FOLDER.match(path.parent.name) if path.parent.name else None
    if folder:
        frame = folder["frame"]
    match = _RIG_NAME.match(path.stem)
    if match:
        return frame or (match["frame"] or ""), match["camera"]
    return frame, path.stem


def missing_images(views: list[CameraView]) -> list[Path]:
    return [v.image_path for v in views if v.image_path is not None and not v.image_path.is_file()]
