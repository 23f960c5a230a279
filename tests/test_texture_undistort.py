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


def test_texture_images_are_resampled_from_the_raw_ones_on_whole_pixel_principal_points(imported):
    import pycolmap

    capture, ws, root = imported
    # COLMAP's own undistortion of the same model, for comparison
    pycolmap.undistort_images(str(root / "colmap"), str(ws / "distorted" / "sparse"), str(capture), output_type="COLMAP")
    raw_model = pycolmap.Reconstruction(str(ws / "distorted" / "sparse"))
    colmap_model = pycolmap.Reconstruction(str(root / "colmap" / "sparse"))
    ours_model = pycolmap.Reconstruction(str(ws / "sparse"))
    raw_by_name = {im.name: im for im in raw_model.images.values()}
    colmap_by_name = {im.name: im for im in colmap_model.images.values()}
    checked = 0
    for image in ours_model.images.values():
        ours = cv2.imread(str(ws / "images" / image.name), cv2.IMREAD_UNCHANGED).astype(np.int32)
        theirs = cv2.imread(str(root / "colmap" / "images" / image.name), cv2.IMREAD_UNCHANGED).astype(np.int32)
        cam, colmap_cam = ours_model.cameras[image.camera_id], colmap_model.cameras[colmap_by_name[image.name].camera_id]
        raw_cam = raw_model.cameras[raw_by_name[image.name].camera_id]
        if "TEXTURE" not in image.name:  # the stereo images and cameras stay COLMAP's
            assert np.array_equal(ours, theirs) and np.array_equal(cam.params, colmap_cam.params), image.name
            continue
        raw = cv2.imread(str(capture / image.name), cv2.IMREAD_UNCHANGED)
        # the map is COLMAP's: a bilinear remap through COLMAP's camera is COLMAP's image up to rounding
        mx, my = undistortion_map(raw_cam, colmap_cam)
        bilinear = cv2.remap(raw, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT).astype(np.int32)
        assert np.abs(bilinear - theirs).max() <= 3 and np.abs(bilinear - theirs).mean() < 0.3, image.name
        # our camera: COLMAP's focal lengths and size, the principal point moved by at most half a
        # pixel to a whole number of pixels from the raw camera's; the 2D points moved with it
        assert (cam.width, cam.height) == (colmap_cam.width, colmap_cam.height)
        assert np.allclose(cam.params[:2], colmap_cam.params[:2], rtol=0, atol=1e-9)
        shift = np.array([cam.principal_point_x - colmap_cam.principal_point_x,
                          cam.principal_point_y - colmap_cam.principal_point_y])
        assert np.all(np.abs(shift) <= 0.5 + 1e-9) and np.abs(shift).max() > 0.01
        offset = np.array([cam.principal_point_x - raw_cam.principal_point_x, cam.principal_point_y - raw_cam.principal_point_y])
        assert np.allclose(offset, np.round(offset), atol=1e-9)
        mine = np.array([p.xy for p in image.points2D])
        colmap_xy = np.array([p.xy for p in colmap_by_name[image.name].points2D])
        assert len(mine) and np.allclose(mine - colmap_xy, shift, atol=1e-9)
        # where the lens barely distorts (the middle), the image is the raw one shifted by whole pixels
        mx, my = undistortion_map(raw_cam, cam)
        h, w = cam.height, cam.width
        centre = (slice(h // 2 - 20, h // 2 + 20), slice(w // 2 - 20, w // 2 + 20))
        assert np.abs(mx[centre] - np.round(mx[centre])).max() < 0.05  # measured 0.034 px
        ox, oy = int(np.round(mx[centre][0, 0])) - (w // 2 - 20), int(np.round(my[centre][0, 0])) - (h // 2 - 20)
        copied = raw[h // 2 - 20 + oy:h // 2 + 20 + oy, w // 2 - 20 + ox:w // 2 + 20 + ox].astype(np.int32)
        assert np.abs(ours[centre] - copied).mean() < 1.0, image.name
        checked += 1
    assert checked == 2
