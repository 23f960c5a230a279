"""Smoothing: Taubin keeps volume while removing noise; presets; boundaries stay put."""
import numpy as np
import pytest

from samples.holes import noisy_sphere, sphere_rms
from blender_addon.geometry import PRESETS, find_boundary_loops, shapes, smooth


@pytest.fixture(scope="module")
def sphere():
    return noisy_sphere(radius=50.0, noise_mm=0.5)


def test_taubin_halves_the_noise_and_keeps_the_volume(sphere):
    clean, noisy, faces = sphere
    out, report = smooth(noisy, faces, method="taubin", iterations=10)
    assert sphere_rms(out, 50.0) <= 0.5 * sphere_rms(noisy, 50.0)
    assert abs(shapes.signed_volume(out, faces) / shapes.signed_volume(noisy, faces) - 1) < 0.005
    assert abs(shapes.signed_volume(out, faces) / shapes.signed_volume(clean, faces) - 1) < 0.005
    assert report.method == "taubin" and report.vertices_moved == len(noisy) and report.max_displacement > 0


def test_plain_laplacian_shrinks_which_is_why_taubin_is_the_default(sphere):
    _, noisy, faces = sphere
    out, _ = smooth(noisy, faces, method="laplacian", iterations=10)
    assert shapes.signed_volume(out, faces) < 0.98 * shapes.signed_volume(noisy, faces)


def test_presets_light_and_aggressive(sphere):
    _, noisy, faces = sphere
    light, light_report = smooth(noisy, faces, preset=0)
    strong, strong_report = smooth(noisy, faces, preset=2)
    noise = sphere_rms(noisy, 50.0)
    assert sphere_rms(strong, 50.0) < sphere_rms(light, 50.0) < noise
    assert sphere_rms(strong, 50.0) <= 0.4 * noise
    for out in (light, strong):
        assert abs(shapes.signed_volume(out, faces) / shapes.signed_volume(noisy, faces) - 1) < 0.005
    assert light_report.method == "taubin" and strong_report.method == "bilateral"
    assert sorted(PRESETS) == [0, 2]
    with pytest.raises(ValueError, match="ftype"):
        smooth(noisy, faces, preset=1)


def test_bilateral_filter_keeps_a_crease_that_laplacian_rounds_off():
    v, f = shapes.grid(41, 21, spacing=1.0)
    ridge = 20.0
    v[:, 2] = -np.abs(v[:, 0] - ridge)  # a 90 degree roof along x = 20
    rng = np.random.default_rng(2)
    noisy = v.copy()
    noisy[:, 2] += rng.normal(0, 0.1, len(v))
    on_ridge = np.abs(v[:, 0] - ridge) < 1e-9
    inner = (v[:, 1] > 3) & (v[:, 1] < 17)
    err = {}
    for method in ("bilateral", "laplacian"):
        out, _ = smooth(noisy, f, method=method, iterations=10)
        err[method] = np.abs(out[on_ridge & inner, 2] - v[on_ridge & inner, 2]).mean()
    assert err["bilateral"] < 0.5 * err["laplacian"]


def test_open_border_stays_fixed_unless_asked():
    v, f = shapes.grid(15, 15)
    rng = np.random.default_rng(0)
    noisy = v + rng.normal(0, 0.05, v.shape)
    border = find_boundary_loops(f, len(v))[0]
    given = noisy.copy()
    out, _ = smooth(noisy, f, method="taubin", iterations=5)
    assert np.array_equal(noisy, given)  # input untouched
    assert np.array_equal(out[border], noisy[border])
    loose, _ = smooth(noisy, f, method="taubin", iterations=5, fix_boundary=False)
    assert not np.allclose(loose[border], noisy[border])


def test_options_are_checked():
    v, f = shapes.icosphere(1)
    with pytest.raises(ValueError, match="mu"):
        smooth(v, f, method="taubin", lam=0.5, mu=-0.4)
    with pytest.raises(ValueError):
        smooth(v, f, method="gaussian")


def test_meshes_without_faces_pass_through():
    v = np.random.default_rng(0).random((5, 3))
    for preset in (0, 2):
        out, report = smooth(v, np.zeros((0, 3), int), preset=preset)
        assert np.array_equal(out, v) and report.vertices_moved == 0


def _tangential(before: np.ndarray, after: np.ndarray, normals: np.ndarray) -> np.ndarray:
    d = after - before
    return np.linalg.norm(d - normals * np.einsum("ij,ij->i", d, normals)[:, None], axis=1)


def test_smoothing_a_clean_scan_does_not_slide_its_vertices():
    """A Poisson mesh of the true face (uneven triangles): the umbrella operator's tangential part
    slid vertices 0.2 mm on average (up to 0.5 mm) along the surface; moving along normals only keeps
    every vertex, and the colour and UVs it carries, at its surface point (issue 20)."""
    from samples.holes import poisson_face_scan
    from blender_addon.geometry.smoothing import vertex_normals

    v, f = poisson_face_scan()
    n = vertex_normals(v, f)
    for preset in (0, 2):
        out, _ = smooth(v, f, preset=preset)
        drift = _tangential(v, out, n)
        assert drift.mean() <= 0.005 and drift.max() <= 0.05, (preset, drift.mean(), drift.max())
        sliding, _ = smooth(v, f, preset=preset, normal_only=False)
        assert _tangential(v, sliding, n).mean() > 0.1  # what the check would catch


def test_noise_is_removed_along_the_normal(sphere):
    clean, noisy, faces = sphere
    radial = clean / np.linalg.norm(clean, axis=1, keepdims=True)
    for preset in (0, 2):
        out, _ = smooth(noisy, faces, preset=preset)
        assert sphere_rms(out, 50.0) <= 0.5 * sphere_rms(noisy, 50.0)
        # each vertex stays on its own ray from the centre: where its colour was sampled
        assert (_tangential(noisy, out, radial).mean()) <= 0.05
