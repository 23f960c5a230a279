"""Capture -> COLMAP workspace: fixed poses, sparse points against ground truth, the dense layout."""
import shutil
from pathlib import Path

import numpy as np
import pycolmap
import pytest

from colmap_bridge import CaptureOptions, ImportOptions, import_rig
from colmap_bridge.colmap_model import reprojection_errors
from colmap_bridge.workspace import read_patch_match_cfg as read_stereo_config
from samples.synthetic import Ellipsoid, synthesize_capture

from .conftest import tree_digest


def _calibrated(capture):
    return {capture.image_name(p): capture.rig.camera(c) for f in capture.frames for c, p in f.images.items()}


@pytest.mark.parametrize("model_dir", ["distorted/sparse", "sparse"])
def test_poses_equal_the_calibration(small_workspace, model_dir):
    rec = pycolmap.Reconstruction(str(small_workspace.workspace / model_dir))
    calibrated = _calibrated(small_workspace.capture)
    assert rec.num_images() == 6 and rec.num_frames() == 1 and rec.num_rigs() == 1
    for image in rec.images.values():
        cam = calibrated[image.name]
        m = image.cam_from_world().matrix()
        np.testing.assert_allclose(m[:, :3], cam.rotation, atol=1e-9)
        np.testing.assert_allclose(m[:, 3], cam.translation, atol=1e-9)


def test_distorted_model_keeps_the_fitted_cameras(small_workspace):
    rec = pycolmap.Reconstruction(str(small_workspace.workspace / "distorted" / "sparse"))
    for image in rec.images.values():
        cam = rec.cameras[image.camera_id]
        assert cam.model.name == "OPENCV"
        exact = _calibrated(small_workspace.capture)[image.name]
        assert cam.focal_length_x == pytest.approx(exact.fx) and cam.principal_point_y == pytest.approx(exact.cy)


def test_sparse_points_reproject_and_lie_on_the_true_surface(small_workspace):
    rec = pycolmap.Reconstruction(str(small_workspace.workspace / "distorted" / "sparse"))
    assert rec.num_points3D() > 500
    assert np.median(reprojection_errors(rec)) <= 0.5
    xyz = np.array([p.xyz for p in rec.points3D.values()])
    s = Ellipsoid()
    a = np.asarray(s.axes)
    q = xyz / a
    f = np.linalg.norm(q, axis=1) - 1
    grad = np.linalg.norm(q / a / np.linalg.norm(q, axis=1, keepdims=True), axis=1)
    dist = np.abs(f / grad)  # first-order distance to the ellipsoid, mm
    assert np.median(dist) < 0.1
    assert np.percentile(dist, 95) < 1.0
    # tracks seen by one vertical pair only are kept (most of a face rig's tracks)
    lengths = np.array([p.track.length() for p in rec.points3D.values()])
    assert (lengths == 2).mean() > 0.5


def test_workspace_layout_is_what_colmap_expects(small_workspace):
    ws = small_workspace.workspace
    rec = pycolmap.Reconstruction(str(ws / "sparse"))
    for image in rec.images.values():
        assert (ws / "images" / image.name).is_file()
        assert rec.cameras[image.camera_id].model.name == "PINHOLE"
    for sub in ("depth_maps", "normal_maps"):
        assert (ws / "stereo" / sub).is_dir()
    config = read_stereo_config(ws)
    assert sorted(Path(n).name for n in config) == [f"STEREO_{c}_000.png" for c in ("1A", "1B", "2A", "2B")]
    for ref, sources in config.items():
        assert "TEXTURE" not in ref and all("STEREO" in s for s in sources)
        assert all((ws / "images" / s).is_file() for s in sources)
    # the vertical partner is the first source
    assert config["frame_000/STEREO_1A_000.png"][0] == "frame_000/STEREO_1B_000.png"
    assert (ws / "stereo" / "fusion.cfg").read_text().split() == list(config)
    assert (ws / "rig.toml").is_file() and (ws / "workspace.json").is_file()


def test_frames_become_colmap_frames_matched_within_themselves(tmp_path):
    cap = synthesize_capture(tmp_path / "cap", width=640, height=512, frames=2, seed=5)
    result = import_rig(cap, tmp_path / "ws")
    rec = pycolmap.Reconstruction(str(tmp_path / "ws" / "sparse"))
    assert rec.num_frames() == 2 and rec.num_images() == 12
    for frame_id in rec.frames:
        folders = {im.name.split("/")[0] for im in rec.images.values() if im.frame_id == frame_id}
        assert len(folders) == 1
    for line in (tmp_path / "ws" / "distorted" / "pairs.txt").read_text().splitlines():
        a, b = line.split()
        assert a.split("/")[0] == b.split("/")[0]
    for ref, sources in read_stereo_config(tmp_path / "ws").items():
        assert {s.split("/")[0] for s in sources} == {ref.split("/")[0]}
    assert result.num_points3D > 1000
    only = import_rig(cap, tmp_path / "ws1", options=ImportOptions(capture=CaptureOptions(frames=("001",))))
    assert list(only.summary["frames"]) == ["001"]


def test_inputs_are_never_modified(small_capture, tmp_path):
    cap = shutil.copytree(small_capture, tmp_path / "cap")
    before = tree_digest(cap)
    import_rig(cap, tmp_path / "ws")
    assert tree_digest(cap) == before


def test_interrupted_import_leaves_nothing_half_written(small_capture, tmp_path, monkeypatch):
    import colmap_bridge.colmap_model.importer as mod

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    ws = tmp_path / "ws"
    monkeypatch.setattr(mod, "undistort_to_workspace", boom)
    with pytest.raises(KeyboardInterrupt):
        import_rig(small_capture, ws)
    assert list(tmp_path.iterdir()) == []

    # an existing workspace survives a failed rerun untouched
    monkeypatch.undo()
    import_rig(small_capture, ws)
    digest = tree_digest(ws)
    monkeypatch.setattr(mod, "undistort_to_workspace", boom)
    with pytest.raises(KeyboardInterrupt):
        import_rig(small_capture, ws)
    assert tree_digest(ws) == digest
    assert [p.name for p in tmp_path.iterdir()] == ["ws"]


def test_middlebury_ring_imports(tmp_path):
    from .conftest import DINO  # 8 views at half size: the tests' own copy

    result = import_rig(DINO, tmp_path / "ws")
    rec = pycolmap.Reconstruction(str(tmp_path / "ws" / "sparse"))
    assert rec.num_images() == 8
    assert result.num_points3D > 60
    xyz = np.array([p.xyz for p in rec.points3D.values()])
    lo, hi = np.array([-61.9, -18.9, -57.8]), np.array([10.9, 68.2, 15.5])  # README's box, mm
    inside = np.all((xyz > lo - 5) & (xyz < hi + 5), axis=1)
    assert inside.mean() > 0.9
    assert np.median(reprojection_errors(pycolmap.Reconstruction(str(tmp_path / "ws" / "distorted" / "sparse")))) <= 0.5


def test_colmap_stereo_fusion_reads_the_workspace(small_workspace, tmp_path):
    """Ground-truth depth and normal maps written into the workspace fuse with COLMAP's own tool."""
    from colmap_bridge.calibration.camera import CalibratedCamera
    from colmap_bridge.workspace.maps import map_path, read_map, write_map
    from samples.synthetic import render

    ws = small_workspace.workspace
    rec = pycolmap.Reconstruction(str(ws / "sparse"))
    scene = Ellipsoid()
    for name in read_stereo_config(ws):
        image = next(im for im in rec.images.values() if im.name == name)
        cam = rec.cameras[image.camera_id]
        m = image.cam_from_world().matrix()
        fx, fy, cx, cy = cam.params
        # COLMAP's dense maps are indexed by the ray through integer pixel (col, row), half a pixel from
        # the sparse convention; shifting the principal point makes render() cast exactly those rays
        pinhole = CalibratedCamera(name=name, width=cam.width, height=cam.height, fx=fx, fy=fy, cx=cx + 0.5,
                                   cy=cy + 0.5, rotation=m[:, :3], translation=m[:, 3])
        _, depth = render(pinhole, scene, colour=False, supersample=1)
        rows, cols = np.mgrid[0:cam.height, 0:cam.width]
        pts_cam = np.stack([(cols - cx) / fx, (rows - cy) / fy, np.ones_like(cols, float)], -1) * depth[..., None]
        normals = scene.normal(((pts_cam.reshape(-1, 3) - m[:, 3]) @ m[:, :3])) @ m[:, :3].T
        normals = np.where(depth.reshape(-1, 1) > 0, normals, 0).reshape(cam.height, cam.width, 3)
        write_map(map_path(ws, name), depth)
        write_map(map_path(ws, name, what="normal"), normals)
        np.testing.assert_array_equal(read_map(map_path(ws, name, what="normal")), normals.astype(np.float32))
    options = pycolmap.StereoFusionOptions()
    options.min_num_pixels = 2  # single-pair surface counts on a rig of vertical pairs
    fused = pycolmap.stereo_fusion(str(tmp_path / "fused.ply"), str(ws), input_type="geometric", options=options,
                                  output_type="PLY")
    assert (tmp_path / "fused.ply").stat().st_size > 0
    xyz = np.array([p.xyz for p in fused.points3D.values()])
    assert len(xyz) > 10000
    a = np.asarray(scene.axes)
    assert np.median(np.abs(np.linalg.norm(xyz / a, axis=1) - 1)) * a.min() < 0.05  # mm, exact maps


def test_bmp_tiff_jpeg_grey_and_colour_images(small_capture, tmp_path):
    import cv2

    cap = shutil.copytree(small_capture, tmp_path / "cap")
    suffixes = {"1A": ".bmp", "1B": ".bmp", "2A": ".tif", "2B": ".bmp", "1C": ".jpg", "2C": ".bmp"}
    for p in sorted((cap / "frame_000").iterdir()):
        cam = p.stem.split("_")[1]
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(p.with_suffix(suffixes[cam])), img)
        p.unlink()
    result = import_rig(cap, tmp_path / "ws")
    assert sorted(Path(n).suffix for n in result.summary["frames"]["000"].values()) == sorted(suffixes.values())
    assert result.num_points3D > 500 and result.median_reprojection_px <= 0.5
    colour = cv2.imread(str(tmp_path / "ws" / "images" / "frame_000" / "TEXTURE_2C_000.bmp"), cv2.IMREAD_UNCHANGED)
    assert colour.ndim == 3  # colour stays colour in the undistorted workspace
