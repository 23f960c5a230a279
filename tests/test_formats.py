""".tka and K/R/t readers, their options, and the sniffing table."""
import numpy as np
import pytest

from colmap_bridge.calibration import (LengthUnit, PixelCentre, ReaderOptions, TkaDistortion, read_calibration,
                                       read_krt, read_tka, sniff_format, write_krt, write_tka)
from samples.synthetic import face_rig

from .conftest import MIDDLEBURY, WILLSON


def test_tka_round_trip(tmp_path):
    for cam in face_rig(seed=2):
        path = write_tka(tmp_path / f"calib_{cam.name}.tka", cam, pixel_size_mm=0.0048)
        back = read_tka(path)[0]
        assert back.name == cam.name
        np.testing.assert_allclose([back.fx, back.fy, back.cx, back.cy], [cam.fx, cam.fy, cam.cx, cam.cy], rtol=1e-12)
        np.testing.assert_allclose(back.rotation, cam.rotation, atol=1e-12)
        np.testing.assert_allclose(back.translation, cam.translation, atol=1e-9)
        pts = np.random.default_rng(0).normal(0, 50, (100, 3))
        np.testing.assert_allclose(back.project(pts)[0], cam.project(pts)[0], atol=1e-9)


def test_tka_options_change_the_reading(tmp_path):
    cam = face_rig(seed=2)[0]
    path = write_tka(tmp_path / "calib_1A.tka", cam, pixel_size_mm=0.0048)
    tsai = read_tka(path)[0]
    half = read_tka(path, ReaderOptions(pixel_centre=PixelCentre.HALF))[0]
    assert tsai.cx - half.cx == pytest.approx(0.5)
    opencv = read_tka(path, ReaderOptions(tka_distortion=TkaDistortion.OPENCV))[0]
    assert opencv.distortion.kind == "opencv"
    # K in 1/mm^2 read as a normalized k1 is a different camera: corners move
    corner = np.array([[0.0, 0.0]])
    assert np.linalg.norm(tsai.pixels_to_normalized(corner) - opencv.pixels_to_normalized(corner)) * tsai.fx > 1.0


def test_tka_rotation_block_on_following_lines(tmp_path):
    text = ("%M\n1 0 0\n0 1 0\n0 0 1\n%X 0\n%Y 0\n%Z -800\n%f 12.5\n%K 0.0004\n%K2 0\n%S 1\n"
            "%x 0.0048\n%y 0.0048\n%a 640\n%b 512\n%is 1280 1024\n%c 0 0\n")
    (tmp_path / "calib_9A.tka").write_text(text)
    cam = read_calibration(tmp_path / "calib_9A.tka")[0]
    assert cam.name == "9A" and (cam.width, cam.height) == (1280, 1024)
    np.testing.assert_allclose(cam.translation, [0, 0, 800])
    assert cam.fx == pytest.approx(12.5 / 0.0048)
    assert cam.distortion.k1 == pytest.approx(0.0004 * 12.5**2)


def test_middlebury_par_file_in_millimetres():
    cams = read_krt(MIDDLEBURY / "dinoSR_par.txt")
    assert len(cams) == 16
    assert cams[0].image_name == "dinoSR0001.png"
    # bounding-box centre of the dino (README, metres) projects into every image
    centre = np.array([[-0.0255, 0.0247, -0.0212]]) * 1000
    for cam in cams:
        uv, z = cam.project(centre)
        assert 0 < uv[0, 0] < 640 and 0 < uv[0, 1] < 480 and 500 < z[0] < 900
    metres = read_krt(MIDDLEBURY / "dinoSR_par.txt", ReaderOptions(krt_unit=LengthUnit.MM))
    np.testing.assert_allclose(metres[0].translation * 1000, cams[0].translation)


def test_krt_round_trip(tmp_path):
    cams = read_krt(MIDDLEBURY / "dinoSR_par.txt")
    path = write_krt(tmp_path / "copy_par.txt", cams)
    again = read_krt(path)
    for a, b in zip(cams, again):
        np.testing.assert_allclose(a.K, b.K)
        np.testing.assert_allclose(a.translation, b.translation, atol=1e-9)


def test_sniffing_table(tmp_path):
    assert sniff_format(WILLSON / "cc_cpcc.dat") == "tsai"
    assert sniff_format(WILLSON / "ecccpcc.dat") == "tsai"
    assert sniff_format(WILLSON / "cc_cd.dat") is None  # calibration points, not a camera
    assert sniff_format(MIDDLEBURY / "dinoSR_par.txt") == "krt"
    (tmp_path / "x.tka").write_text("%f 1\n")
    assert sniff_format(tmp_path / "x.tka") == "tka"
