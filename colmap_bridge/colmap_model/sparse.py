"""Sparse points triangulated with the calibrated poses held fixed.

PatchMatch's source-view choice and depth ranges, and fusion's choice of neighbours, come
from the sparse tracks, so even a fully calibrated rig needs them.
"""
from __future__ import annotations

import itertools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import atomic
from ..rig.capture import Capture
from ..validation import at_least, check_fields, positive


@dataclass(frozen=True, kw_only=True)
class SparseOptions:
    max_num_features: int = 8192
    min_num_matches: int = 15
    # Tracks seen by one vertical pair only are most of a face rig's tracks; COLMAP drops them by default.
    keep_two_view_tracks: bool = True
    max_reproj_error_px: float = 4.0
    num_threads: int | None = None  # None: every core
    seed: int = 0  # fixes RANSAC, so reruns give the same points

    def validate(self) -> "SparseOptions":
        check_fields(self)
        positive(self, "max_num_features", "min_num_matches", "max_reproj_error_px", "num_threads")
        at_least(self, 0, "seed")
        return self

    @property
    def colmap_threads(self) -> int:
        return -1 if self.num_threads is None else self.num_threads


def quiet_colmap() -> None:
    import pycolmap

    pycolmap.logging.minloglevel = 2  # warnings and errors only; progress is ours to show


def frame_pairs(capture: Capture) -> list[tuple[str, str]]:
    """Image pairs to match: every pair within a frame (the subject moves between frames)."""
    pairs = []
    for frame in capture.frames:
        names = [capture.image_name(frame.images[c.name]) for c in capture.rig.cameras]
        pairs += list(itertools.combinations(names, 2))
    return pairs


def _write_database(path: Path, reconstruction) -> None:
    import pycolmap

    with pycolmap.Database.open(str(path)) as db:
        for cam in reconstruction.cameras.values():
            db.write_camera(cam, use_camera_id=True)
        for rig in reconstruction.rigs.values():
            db.write_rig(rig, use_rig_id=True)
        for frame in reconstruction.frames.values():
            db.write_frame(frame, use_frame_id=True)
        for image in reconstruction.images.values():
            db.write_image(image, use_image_id=True)


def triangulate_sparse(reconstruction, capture: Capture, workdir: str | Path, options: SparseOptions = SparseOptions(),
                       cancel=None):
    """Extract, match and triangulate; returns a new Reconstruction with the same poses.

    ``workdir`` receives ``database.db``, ``pairs.txt`` and the triangulated model in ``sparse/``;
    all are rebuilt on every call.
    """
    import pycolmap

    quiet_colmap()
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    db_path = workdir / "database.db"
    tmp_db = workdir / ".tmp-database.db"
    if tmp_db.exists():
        tmp_db.unlink()
    _write_database(tmp_db, reconstruction)

    names = [im.name for im in sorted(reconstruction.images.values(), key=lambda im: im.image_id)]
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = options.colmap_threads
    extraction.sift.max_num_features = options.max_num_features
    pycolmap.extract_features(str(tmp_db), str(capture.root), image_names=names, extraction_options=extraction,
                              device=pycolmap.Device.cpu, cancellation_token=cancel)

    pairs_path = atomic.write_text(workdir / "pairs.txt", "".join(f"{a} {b}\n" for a, b in frame_pairs(capture)))
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = options.colmap_threads
    verification = pycolmap.TwoViewGeometryOptions()
    verification.min_num_inliers = options.min_num_matches
    verification.ransac.random_seed = options.seed
    pycolmap.match_image_pairs(str(tmp_db), matching_options=matching,
                               pairing_options=pycolmap.ImportedPairingOptions(match_list_path=str(pairs_path)),
                               verification_options=verification, device=pycolmap.Device.cpu, cancellation_token=cancel)
    os.replace(tmp_db, db_path)

    tri = pycolmap.IncrementalPipelineOptions()
    tri.min_num_matches = options.min_num_matches
    tri.num_threads = options.colmap_threads
    tri.random_seed = options.seed
    tri.triangulation.ignore_two_view_tracks = not options.keep_two_view_tracks
    tri.triangulation.random_seed = options.seed
    # Calibrated distortion coefficients can be large (long lenses); they are not "bogus".
    tri.max_extra_param = np.finfo(np.float64).max
    tri.triangulation.max_extra_param = np.finfo(np.float64).max
    tri.mapper.max_extra_param = np.finfo(np.float64).max
    tri.mapper.filter_max_reproj_error = options.max_reproj_error_px
    # The calibration is the truth: nothing about the cameras or the rig may move.
    tri.fix_existing_frames = True
    tri.mapper.fix_existing_frames = True
    tri.constant_rigs = set(reconstruction.rigs)
    tri.mapper.constant_rigs = set(reconstruction.rigs)
    tri.constant_cameras = set(reconstruction.cameras)
    tri.mapper.constant_cameras = set(reconstruction.cameras)
    tri.ba_refine_sensor_from_rig = False
    tri.ba_refine_focal_length = False
    tri.ba_refine_principal_point = False
    tri.ba_refine_extra_params = False
    out = workdir / "sparse"
    out.mkdir(exist_ok=True)
    return pycolmap.triangulate_points(reconstruction, str(db_path), str(capture.root), str(out), clear_points=True,
                                       options=tri, refine_intrinsics=False, cancellation_token=cancel)


def reprojection_errors(reconstruction) -> np.ndarray:
    """Per-observation reprojection error in pixels, (N,)."""
    errs = []
    for image in reconstruction.images.values():
        cam = reconstruction.cameras[image.camera_id]
        pose = image.cam_from_world()
        for p2d in image.points2D:
            if not p2d.has_point3D():
                continue
            xyz = reconstruction.points3D[p2d.point3D_id].xyz
            uv = cam.img_from_cam(pose * xyz)
            errs.append(np.linalg.norm(np.asarray(uv) - p2d.xy))
    return np.asarray(errs)
