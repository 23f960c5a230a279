"""Space carving against analytic textured shapes."""
import numpy as np
import pytest

from colmap_bridge.volume import CarveOptions, HullOptions, space_carve, visual_hull
from colmap_bridge.volume.carve import noise_level
from colmap_bridge.volume.marching import edges_shared_twice
from tests.fixtures.volume_scenes import Sphere, ring

CENTRE = np.array([3.0, -2.0, 1.0])
RADIUS = 40.0


def _capture(scene, size=200, lamps=None):
    focal = 2.5 * size  # 0.8 mm per pixel at the sphere for 200 px
    cams = (ring(8, 400.0, size, focal) + ring(4, 400.0, size, focal, height=250.0, phase=0.3)
            + ring(4, 400.0, size, focal, height=-250.0, phase=0.3))
    renders = [scene.render(c, seed=i, lamps=lamps) for i, c in enumerate(cams)]
    return cams, [r[0] for r in renders], [r[1] for r in renders]


def test_carving_a_textured_sphere_from_a_loose_hull_recovers_it_within_a_voxel():
    scene = Sphere(CENTRE, RADIUS)
    cams, images, sils = _capture(scene)
    # a loose hull: only three of the sixteen silhouettes
    loose = [s if i in (0, 3, 5) else None for i, s in enumerate(sils)]
    hull = visual_hull(cams, loose, np.full(3, -50.0), np.full(3, 50.0), HullOptions(voxel_mm=1.0))
    hv, _ = hull.mesh()
    assert np.percentile(scene.distance(hv), 90) > 5.0  # far from the sphere: carving has work to do
    result = space_carve(cams, images, hull, CarveOptions(voxel_mm=1.0), silhouettes=sils)
    assert result.passes[-1] <= 1e-3 * result.occupancy.size  # converged
    verts, faces = result.mesh()
    assert edges_shared_twice(faces)
    d = scene.distance(verts)
    assert (d <= result.voxel_mm).mean() >= 0.95
    assert np.percentile(d, 99) <= 2.0 * result.voxel_mm
    # true surface is not carved away: no removed voxel lies more than a voxel inside the sphere
    before, _ = hull.occupancy(result.voxel_mm)
    removed = result.origin + np.argwhere(before & ~result.occupancy) * result.voxel_mm
    assert scene.inside(removed, margin=result.voxel_mm).mean() < 1e-3
    # and the whole sphere is still covered
    rng = np.random.default_rng(0)
    u = rng.normal(size=(5000, 3))
    surface = CENTRE + RADIUS * u / np.linalg.norm(u, axis=1, keepdims=True)
    from scipy.spatial import cKDTree
    assert np.percentile(cKDTree(verts).query(surface)[0], 95) <= result.voxel_mm


def test_carving_a_shaded_textureless_sphere_recovers_it_within_a_voxel():
    """Uniform matte albedo under three lamps fixed in the world: a surface point has the same
    radiance in every camera, a voxel off the surface sees differently shaded points. The shading
    changes by a few grey levels per millimetre, under the 2 % a single pixel's test allows; the
    patch means (noise shrunk by their pixel count) see it."""
    scene = Sphere(CENTRE, RADIUS)
    cams, images, sils = _capture(scene, lamps=[[1, 1, 1], [-1, 0.3, 0.5], [0.2, -1, -0.6]])
    loose = [s if i in (0, 3, 5) else None for i, s in enumerate(sils)]
    hull = visual_hull(cams, loose, np.full(3, -50.0), np.full(3, 50.0), HullOptions(voxel_mm=1.0))
    hv, _ = hull.mesh()
    assert np.percentile(scene.distance(hv), 90) > 5.0
    result = space_carve(cams, images, hull, CarveOptions(voxel_mm=1.0, patch_px=2.5), silhouettes=sils)
    verts, _ = result.mesh()
    d = scene.distance(verts)
    assert (d <= result.voxel_mm).mean() >= 0.95
    assert np.percentile(d, 99) <= 2.0 * result.voxel_mm
    before, _ = hull.occupancy(result.voxel_mm)
    removed = result.origin + np.argwhere(before & ~result.occupancy) * result.voxel_mm
    assert scene.inside(removed, margin=result.voxel_mm).mean() < 1e-3  # not carved through
    # the voxel's own footprint alone leaves a bulge: the shading is below its threshold
    alone = space_carve(cams, images, hull, CarveOptions(voxel_mm=1.0), silhouettes=sils)
    assert (scene.distance(alone.mesh()[0]) <= alone.voxel_mm).mean() < 0.95


def test_carving_opens_a_concavity_the_visual_hull_fills():
    scene = Sphere(CENTRE, RADIUS, dent_centre=CENTRE + np.array([0.0, 10.0, 42.0]), dent_radius=20.0)
    cams, images, sils = _capture(scene)
    hull = visual_hull(cams, sils, np.full(3, -50.0), np.full(3, 50.0), HullOptions(voxel_mm=1.0))
    result = space_carve(cams, images, hull, CarveOptions(voxel_mm=1.0), silhouettes=sils)
    hv, _ = hull.mesh()
    cv_, _ = result.mesh()
    in_dent = lambda v: np.linalg.norm(v - scene.dc, axis=1) < scene.dr + 3  # noqa: E731
    hull_err = np.median(scene.distance(hv[in_dent(hv)]))
    carve_err = np.median(scene.distance(cv_[in_dent(cv_)]))
    assert hull_err > 2.0
    assert carve_err < 0.5 * hull_err
    assert (scene.distance(cv_) <= result.voxel_mm).mean() >= 0.92


def test_noise_level_measures_noise_not_texture():
    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:200, 0:200]
    smooth = 100 + 40 * np.sin(x / 15.0) * np.cos(y / 23.0)
    img = smooth + rng.normal(0, 2.0, smooth.shape)
    assert noise_level(img) == pytest.approx(2.0, rel=0.2)


def test_bad_inputs_are_named():
    cams = ring(2, 400.0, 50, 100.0)
    hull = visual_hull(cams, [None, None], np.full(3, -20.0), np.full(3, 20.0), HullOptions(voxel_mm=4.0))
    with pytest.raises(ValueError, match="images"):
        space_carve(cams, [np.zeros((50, 50))], hull)
    with pytest.raises(ValueError, match="image is"):
        space_carve(cams, [np.zeros((50, 50)), np.zeros((40, 50))], hull)
    with pytest.raises(ValueError, match="min_views"):
        space_carve(cams, [np.zeros((50, 50))] * 2, hull, CarveOptions(min_views=1))


def test_carved_depth_maps_match_the_surface():
    from colmap_bridge.volume.uses import carve_depth_maps

    scene = Sphere(CENTRE, RADIUS)
    cams, images, sils = _capture(scene, size=120)
    hull = visual_hull(cams, sils, np.full(3, -50.0), np.full(3, 50.0), HullOptions(voxel_mm=1.5))
    result = space_carve(cams, images, hull, CarveOptions(voxel_mm=1.5), silhouettes=sils)
    (depth, normal), = carve_depth_maps(result, cams[:1], pixel_offset=0.5)
    cam = cams[0]
    u, v = np.meshgrid(np.arange(cam.width) + 0.5, np.arange(cam.height) + 0.5)
    rays = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3) @ np.linalg.inv(cam.K).T
    dist = scene.first_hit(cam.centre, (rays @ cam.R) / np.linalg.norm(rays, axis=1, keepdims=True))
    true = (dist / np.linalg.norm(rays, axis=1)).reshape(depth.shape)
    both = np.isfinite(true) & (depth > 0)
    assert both.sum() > 0.9 * np.isfinite(true).sum()
    assert np.median(np.abs(depth[both] - true[both])) < 0.5 * result.voxel_mm
    assert np.all(normal[both][:, 2] < 0)  # facing the camera
