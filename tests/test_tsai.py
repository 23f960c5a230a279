"""Tsai files as Willson's code writes them, and the exact projection."""
import numpy as np
import pytest

from colmap_bridge.calibration import read_calibration, read_tsai
from colmap_bridge.calibration.distortion import InverseRadial
from colmap_bridge.calibration.tsai import TsaiParameters, format_tsai, parse_tsai, write_tsai
from colmap_bridge.errors import CalibrationError

from .conftest import WILLSON


def _reprojection(params_file, points_file):
    params = parse_tsai(params_file.read_text(), params_file)
    data = np.loadtxt(points_file)
    err = np.linalg.norm(params.project(data[:, :3]) - data[:, 3:], axis=1)
    return err.mean(), err.max()


@pytest.mark.parametrize("params, points, limit", [
    ("cc_cpcc.dat", "cc_cd.dat", 0.10), ("ncc_cpcc.dat", "ncc_cd.dat", 0.09),
    ("ecccpcc.dat", "cc_cd.dat", 0.10), ("encccpcc.dat", "ncc_cd.dat", 0.09),
])
def test_willson_sample_reprojects_at_the_noise_level(params, points, limit):
    mean, worst = _reprojection(WILLSON / params, WILLSON / points)
    assert mean <= limit
    assert worst < 0.3  # the data's noise; a wrong model is off by pixels


def test_camera_projection_equals_exact_tsai_projection():
    params = parse_tsai((WILLSON / "ncc_cpcc.dat").read_text(), WILLSON / "ncc_cpcc.dat")
    cam = read_tsai(WILLSON / "ncc_cpcc.dat")[0]
    pts = np.loadtxt(WILLSON / "ncc_cd.dat")[:, :3]
    uv, z = cam.project(pts)
    assert np.all(z > 0)
    # the camera is in COLMAP's pixel convention: integer-centred file pixels + 0.5
    np.testing.assert_allclose(uv - 0.5, params.project(pts), atol=1e-9)


def test_header_variant_and_15_number_variant_give_the_same_camera(tmp_path):
    full = read_tsai(WILLSON / "cc_cpcc.dat")[0]
    header = read_tsai(WILLSON / "ecccpcc.dat")[0]
    assert header.fx == pytest.approx(full.fx) and header.cx == pytest.approx(full.cx)
    numbers = (WILLSON / "cc_cpcc.dat").read_text().split()
    short = tmp_path / "cam.cal"
    short.write_text("\n".join(numbers[4:]))
    cam = read_tsai(short)[0]
    assert cam.width == 0  # unknown until images are seen
    np.testing.assert_allclose([cam.fx, cam.fy, cam.cx, cam.cy], [full.fx, full.fy, full.cx, full.cy])
    np.testing.assert_allclose(cam.rotation, full.rotation)


def test_cardano_and_newton_inverse_distortion_agree():
    params = parse_tsai((WILLSON / "cc_cpcc.dat").read_text(), WILLSON / "cc_cpcc.dat")
    dist = InverseRadial(params.kappa1 * params.f**2)
    ru = np.linspace(0, 0.03, 500)
    xu = np.stack([ru, np.zeros_like(ru)], axis=1)
    from colmap_bridge.calibration.tsai import _tsai_distorted_radius

    rd_cardano = _tsai_distorted_radius(ru * params.f, params.kappa1) / params.f
    np.testing.assert_allclose(dist.distort(xu)[:, 0], rd_cardano, atol=1e-12)
    np.testing.assert_allclose(dist.undistort(dist.distort(xu)), xu, atol=1e-12)


def test_write_then_read_round_trips(tmp_path):
    params = parse_tsai((WILLSON / "ncc_cpcc.dat").read_text(), WILLSON / "ncc_cpcc.dat")
    path = write_tsai(tmp_path / "calib_1A.cal", params)
    again = read_calibration(path)[0]
    assert again.name == "1A"
    assert parse_tsai(path.read_text(), path) == parse_tsai(format_tsai(params), path)


def test_from_camera_reproduces_the_camera():
    from samples.synthetic import face_rig

    cam = face_rig(seed=3)[0]
    params = TsaiParameters.from_camera(cam, pixel_size_mm=0.0048)
    back = params.to_camera(cam.name)
    np.testing.assert_allclose([back.fx, back.fy, back.cx, back.cy], [cam.fx, cam.fy, cam.cx, cam.cy], rtol=1e-12)
    np.testing.assert_allclose(back.rotation, cam.rotation, atol=1e-12)
    assert back.distortion.k1 == pytest.approx(cam.distortion.k1, rel=1e-12)


@pytest.mark.parametrize("text, field", [
    ("", None), ("1 2 3", None), ("576 576 0.023 0.023 0.023 0.023 262 211 1.0 12 abc 1 2 3 0.1 0.2 0.3 0 0", "kappa1"),
    ("576 576 0.023 0.023 0.023 0.023 262 211 1.0 nan 0 1 2 3 0.1 0.2 0.3 0 0", "f"),
    ("576 576 0.023 0.023 0.023 0.023 262 211 1.0 -12 0 1 2 3 0.1 0.2 0.3 0 0", "f"),
])
def test_bad_tsai_files_name_the_field(tmp_path, text, field):
    path = tmp_path / "bad.cal"
    path.write_text(text)
    with pytest.raises(CalibrationError) as e:
        read_tsai(path)
    assert str(path) in str(e.value)
    if field:
        assert f"'{field}'" in str(e.value)
