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


def test_chunked_passes_give_the_same_bits_as_one_pass(monkeypatch):
    """bicubic, project_points and interpolate go through millions of texels in chunks for speed: any
    chunk size gives exactly the numbers of a single pass (chunk edges inside the inputs here)."""
    from blender_addon.texturing import image, surface, visibility
    from blender_addon.texturing.cameras import PinholeCamera

    rng = np.random.default_rng(2)
    photo = rng.random((40, 50, 4)).astype(np.float32)
    uv = rng.uniform(-3, 53, (3001, 2))
    grid = np.stack(np.meshgrid(np.linspace(-20, 20, 30), np.linspace(-15, 15, 24)), axis=-1).reshape(-1, 2)
    vertices = np.concatenate([grid, 100 + 5 * np.sin(grid[:, :1])], axis=1)
    q = np.arange(29 * 23).reshape(23, 29)
    a, b, c, d = (q + 0).ravel(), (q + 1).ravel(), (q + 30).ravel(), (q + 31).ravel()
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    tri = rng.integers(0, len(faces), 2500)
    bary = rng.dirichlet([1, 1, 1], 2500).astype(np.float32)
    normals = surface.vertex_normals(vertices, faces)
    points = surface.interpolate(vertices, faces, tri, bary)
    cam = PinholeCamera(name="c", K=np.array([[80.0, 0, 25], [0, 80.0, 20], [0, 0, 1]]), R=np.eye(3),
                        t=np.zeros(3), width=50, height=40)
    depth = visibility.render_depth(cam, vertices, faces)

    def run():
        proj = visibility.project_points(depth, points, surface.interpolate(normals, faces, tri, bary))
        return [image.bicubic(photo, uv), surface.interpolate(vertices, faces, tri, bary, np.float64),
                proj.uv, proj.z, proj.cos, proj.visible]

    one = run()
    for name, module in (("BICUBIC_CHUNK", image), ("INTERPOLATE_CHUNK", surface), ("PROJECT_CHUNK", visibility)):
        monkeypatch.setattr(module, name, 97)
    chunked = run()
    assert one[-1].any() and not one[-1].all()  # some texels seen, some hidden or facing away
    for x, y in zip(one, chunked):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)
