"""Rig + frames -> a pycolmap Reconstruction whose poses are the calibrated ones."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..calibration.to_colmap import DEFAULT_TOLERANCE_PX, ColmapCamera, fit_colmap_camera
from ..rig.capture import Capture


@dataclass(frozen=True)
class CameraIds:
    camera_id: dict[str, int]  # camera name -> COLMAP camera id (1-based, rig order)
    fits: dict[str, ColmapCamera]


def rigid3d(rotation: np.ndarray, translation: np.ndarray):
    import pycolmap

    return pycolmap.Rigid3d(pycolmap.Rotation3d(np.asarray(rotation, dtype=np.float64)), np.asarray(translation, dtype=np.float64))


def build_reconstruction(capture: Capture, *, tolerance_px: float = DEFAULT_TOLERANCE_PX):
    """One Camera per rig camera, one Rig, one Frame per capture instant, all posed.

    Image names are paths relative to the capture root. Returns (reconstruction, CameraIds).
    """
    import pycolmap

    rec = pycolmap.Reconstruction()
    cameras = capture.rig.cameras
    fits = {c.name: fit_colmap_camera(c, tolerance_px=tolerance_px) for c in cameras}
    ids = {c.name: i + 1 for i, c in enumerate(cameras)}
    for cam in cameras:
        rec.add_camera(fits[cam.name].to_pycolmap(ids[cam.name]))

    ref = cameras[0]
    rig = pycolmap.Rig(rig_id=1)
    rig.add_ref_sensor(rec.cameras[ids[ref.name]].sensor_id)
    ref_r, ref_t = ref.rotation, ref.translation
    for cam in cameras[1:]:
        # cam_from_rig = cam_from_world * world_from_ref
        r = cam.rotation @ ref_r.T
        t = cam.translation - r @ ref_t
        rig.add_sensor(rec.cameras[ids[cam.name]].sensor_id, rigid3d(r, t))
    rec.add_rig(rig)

    image_id = 1
    for frame_id, frame in enumerate(capture.frames, start=1):
        fr = pycolmap.Frame(frame_id=frame_id)
        fr.rig_id = 1
        fr.rig_from_world = rigid3d(ref_r, ref_t)
        images = []
        for cam in cameras:
            im = pycolmap.Image(image_id=image_id, camera_id=ids[cam.name], name=capture.image_name(frame.images[cam.name]))
            im.frame_id = frame_id
            fr.add_data_id(im.data_id)
            images.append(im)
            image_id += 1
        rec.add_frame(fr)
        for im in images:
            rec.add_image(im)
    return rec, CameraIds(ids, fits)
