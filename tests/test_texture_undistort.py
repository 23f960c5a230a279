"""The texture images of the import: rewarped by Lanczos through COLMAP's own camera pair (issue 20)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from colmap_bridge import import_rig
from colmap_bridge.colmap_model.texture_undistort import undistortion_map


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    from samples.generator.generate import SampleSettings, generate

    root = tmp_path_factory.mktemp("undistort")
    s = SampleSettings(width=320, height=256, renderer="raster", image_format="png", markers=0, albedo="detailed",
                       albedo_detail=4.0, corner_distortion_px=8.0)
    capture = generate(root / "cap", s)
    import_rig(capture, root / "ws")
    return capture, root / "ws", root


def test_texture_images_are_lanczos_resamplings_of_the_raw_ones_on_colmaps_geometry(imported):
    import pycolmap

    capture, ws, root = imported
    # COLMAP's own undistortion of the same model, for comparison
    pycolmap.undistort_images(str(root / "colmap"), str(ws / "distorted" / "sparse"), str(capture), output_type="COLMAP")
    raw_model = pycolmap.Reconstruction(str(ws / "distorted" / "sparse"))
    out_model = pycolmap.Reconstruction(str(ws / "sparse"))
    raw_by_name = {im.name: im for im in raw_model.images.values()}
    checked = 0
    for image in out_model.images.values():
        ours = cv2.imread(str(ws / "images" / image.name), cv2.IMREAD_UNCHANGED).astype(np.int32)
        theirs = cv2.imread(str(root / "colmap" / "images" / image.name), cv2.IMREAD_UNCHANGED).astype(np.int32)
        if "TEXTURE" not in image.name:
            assert np.array_equal(ours, theirs), image.name  # the stereo images stay COLMAP's
            continue
        raw = cv2.imread(str(capture / image.name), cv2.IMREAD_UNCHANGED)
        mx, my = undistortion_map(raw_model.cameras[raw_by_name[image.name].camera_id], out_model.cameras[image.camera_id])
        bilinear = cv2.remap(raw, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT).astype(np.int32)
        # the map is COLMAP's: a bilinear remap through it is COLMAP's image up to rounding
        assert np.abs(bilinear - theirs).max() <= 3 and np.abs(bilinear - theirs).mean() < 0.3, image.name
        # and the workspace holds a sharper resampling of the same pixels: not COLMAP's, but close
        inside = cv2.erode((theirs.max(axis=2) > 20).astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
        diff = np.abs(ours - theirs)[inside]
        assert 0.2 < diff.mean() < 3.0 and ours.shape == theirs.shape, (image.name, diff.mean())
        checked += 1
    assert checked == 2
