"""The bake's cubic photo look-up: through the pixel values, exact on ramps, clamped at the edges."""
import numpy as np

from blender_addon.texturing.image import bicubic


def test_cubic_lookup_passes_through_pixels_and_reproduces_ramps():
    rng = np.random.default_rng(0)
    h, w = 37, 53
    img = rng.random((h, w, 4)).astype(np.float32)
    yy, xx = np.mgrid[0:h, 0:w]
    centres = np.stack([xx.ravel() + 0.5, yy.ravel() + 0.5], axis=1)
    np.testing.assert_allclose(bicubic(img, centres), img.reshape(-1, 4), atol=1e-6)
    ramp = (0.25 * xx + 0.5 * yy).astype(np.float32)
    inside = rng.uniform([2.0, 2.0], [w - 2.0, h - 2.0], (5000, 2))  # every tap inside the image
    np.testing.assert_allclose(bicubic(ramp, inside), 0.25 * (inside[:, 0] - 0.5) + 0.5 * (inside[:, 1] - 0.5),
                               atol=2e-5)


def test_cubic_lookup_clamps_outside_and_reads_8_bit_photos_as_floats():
    rng = np.random.default_rng(1)
    photo = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    uv = rng.uniform(-5, 35, (4000, 2))
    a, b = bicubic(photo, uv), bicubic(photo.astype(np.float32), uv)
    assert a.dtype == np.float32
    np.testing.assert_array_equal(a, b)
    flat = np.full((20, 30), 7.0, np.float32)
    np.testing.assert_allclose(bicubic(flat, uv), 7.0, rtol=1e-6)  # far outside: the edge value
