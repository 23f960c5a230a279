"""COLMAP cameras reproduce the exact calibration over the whole image (checked with pycolmap itself)."""
import numpy as np
import pycolmap
import pytest

from colmap_bridge.calibration import InverseRadial, OpenCVDistortion, read_tsai
from colmap_bridge.calibration.to_colmap import fit_colmap_camera, image_grid
from samples.synthetic import face_rig

from .conftest import WILLSON, WILLSON_HEIGHT


def colmap_vs_exact_px(cam, fit, step=1.0):
    """Max |COLMAP's projection of the exact ray through each pixel - the pixel| over the full image."""
    pc = fit.to_pycolmap(1)
    uv = image_grid(cam.width, cam.height, step)
    xu = cam.pixels_to_normalized(uv)
    back = np.asarray(pc.img_from_cam(np.hstack([xu, np.ones((len(xu), 1))])))
    return float(np.linalg.norm(back - uv, axis=1).max())


def willson(name):
    return read_tsai(WILLSON / name)[0].replace(height=WILLSON_HEIGHT)


@pytest.mark.parametrize("name", ["cc_cpcc.dat", "ncc_cpcc.dat"])
def test_willson_cameras_within_a_hundredth_of_a_pixel(name):
    cam = willson(name)
    fit = fit_colmap_camera(cam)
    assert fit.model == "FULL_OPENCV"  # k1 + k2 alone leave ~0.02 px on these cameras
    assert fit.max_residual_px <= 0.01
    assert colmap_vs_exact_px(cam, fit) <= 0.01


@pytest.mark.parametrize("corner_px", [5.0, 25.0, -15.0])
def test_realistic_rig_cameras_within_a_hundredth_of_a_pixel(corner_px):
    for cam in face_rig(corner_distortion_px=corner_px, seed=7):
        fit = fit_colmap_camera(cam)
        assert fit.max_residual_px <= 0.01, (cam.name, fit)
        assert colmap_vs_exact_px(cam, fit, step=2.0) <= 0.01


def test_simplest_model_is_chosen():
    cam = face_rig(seed=1)[0]
    assert fit_colmap_camera(cam).model == "OPENCV"  # mild distortion: k1, k2 suffice
    assert fit_colmap_camera(cam.replace(distortion=InverseRadial(0.0))).model == "PINHOLE"
    exact = cam.replace(distortion=OpenCVDistortion(k1=-0.1, k2=0.02))
    fit = fit_colmap_camera(exact)
    assert fit.model == "OPENCV" and fit.max_residual_px < 1e-6


def test_copying_kappa1_into_k1_would_be_wrong():
    """The mistake the fit exists to avoid: it misses by far more than the fit does."""
    cam = willson("ncc_cpcc.dat")
    fit = fit_colmap_camera(cam)
    naive = type(fit)("OPENCV", fit.width, fit.height, fit.params[:4] + (cam.distortion.k1, 0.0, 0.0, 0.0), 0.0)
    assert colmap_vs_exact_px(cam, naive, step=4.0) > 1.0
    assert colmap_vs_exact_px(cam, fit, step=4.0) < 0.01


def test_fx_fy_and_principal_point_carry_over():
    cam = willson("ncc_cpcc.dat")
    fit = fit_colmap_camera(cam)
    pc = fit.to_pycolmap(1)
    assert pc.focal_length_x == pytest.approx(cam.fx) and pc.focal_length_y == pytest.approx(cam.fy)
    assert pc.principal_point_x == pytest.approx(cam.cx) and pc.principal_point_y == pytest.approx(cam.cy)
    assert cam.fx != pytest.approx(cam.fy, rel=1e-6)  # sx != 1 in this calibration


def test_a_fit_is_remembered_by_what_it_depends_on(monkeypatch):
    from colmap_bridge.calibration import to_colmap

    fitted = []
    real = to_colmap._fit
    monkeypatch.setattr(to_colmap, "_FITS", {})
    monkeypatch.setattr(to_colmap, "_fit", lambda cam, *a: fitted.append(cam.name) or real(cam, *a))
    cam = face_rig(corner_distortion_px=5.0)[0]
    first = fit_colmap_camera(cam)
    moved = cam.replace(name="moved", translation=cam.translation + 100.0)  # another pose: the same fit
    assert fit_colmap_camera(moved) == first and fitted == [cam.name]
    other = cam.replace(name="other", distortion=InverseRadial(2 * cam.distortion.k1))
    assert fit_colmap_camera(other) != first and fitted == [cam.name, "other"]
    assert fit_colmap_camera(cam, tolerance_px=0.5) is not first  # another tolerance is another fit
