"""The visual hull against exact visual hulls of analytic shapes."""
import cv2
import numpy as np
import pytest

from colmap_bridge.volume import HullOptions, visual_hull
from colmap_bridge.volume.marching import edges_shared_twice, march_grid
from tests.fixtures.volume_scenes import Sphere, exact_hull_field, ring

CENTRE = np.array([3.0, -2.0, 1.0])
RADIUS = 40.0
LO, HI = np.full(3, -70.0), np.full(3, 70.0)


def _cameras():
    # 1 px = 1 mm at the sphere
    return ring(8, 400.0, 160, 400.0) + ring(3, 400.0, 160, 400.0, height=250.0, phase=0.3)


@pytest.fixture(scope="module")
def sphere_hull():
    cams = _cameras()
    scene = Sphere(CENTRE, RADIUS)
    return cams, visual_hull(cams, [scene.silhouette(c) for c in cams], LO, HI, HullOptions(voxel_mm=1.0))


def test_marching_tetrahedra_is_closed_and_accurate():
    x = np.linspace(-1.2, 1.2, 31)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    verts, faces = march_grid(1 - np.sqrt(X**2 + Y**2 + Z**2), np.full(3, -1.2), x[1] - x[0])
    assert edges_shared_twice(faces)
    assert len(verts) - len(faces) * 3 // 2 + len(faces) == 2  # a sphere's Euler characteristic
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    assert np.all(np.einsum("ij,ij->i", np.cross(b - a, c - a), a + b + c) > 0)  # wound outwards
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6
    assert volume == pytest.approx(4 / 3 * np.pi, rel=0.01)
    assert np.abs(np.linalg.norm(verts, axis=1) - 1).max() < 0.01


def test_sphere_hull_equals_exact_visual_hull_within_a_voxel(sphere_hull):
    cams, hull = sphere_hull
    h = hull.voxel_mm
    rng = np.random.default_rng(0)
    pts = rng.uniform(-60, 60, (100_000, 3))
    exact = exact_hull_field(cams, CENTRE, RADIUS, pts)
    field = hull.field(pts)
    assert not np.any((exact > h) & (field < 0))  # inside the true hull by a voxel, inside ours
    assert not np.any((exact < -h) & (field > 0))
    verts, faces = hull.mesh()
    assert edges_shared_twice(faces)
    assert np.abs(exact_hull_field(cams, CENTRE, RADIUS, verts)).max() <= h
    # the hull contains the shape
    d = rng.normal(size=(20_000, 3))
    surface = CENTRE + RADIUS * d / np.linalg.norm(d, axis=1, keepdims=True)
    assert hull.field(surface).min() >= -h


def test_dilated_mesh_and_depth_ranges_hold_the_surface(sphere_hull):
    cams, hull = sphere_hull
    tol = hull.tolerance_mm
    verts, faces = hull.mesh(tol)
    assert edges_shared_twice(faces)
    assert np.abs(hull.field(verts) + tol).max() < 0.3 * hull.voxel_mm  # linear interpolation of a min of fields
    cam = cams[0]
    near, far = hull.depth_ranges(cam)
    scene = Sphere(CENTRE, RADIUS)
    u, v = np.meshgrid(np.arange(cam.width) + 0.5, np.arange(cam.height) + 0.5)
    rays = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3) @ np.linalg.inv(cam.K).T
    dist = scene.first_hit(cam.centre, (rays @ cam.R) / np.linalg.norm(rays, axis=1, keepdims=True))
    depth = (dist / np.linalg.norm(rays, axis=1)).reshape(near.shape)  # rays have z = 1
    seen = np.isfinite(depth)
    assert np.all(near[seen] > 0) and np.all(near[seen] <= depth[seen]) and np.all(depth[seen] <= far[seen])
    assert np.median(far[seen] - near[seen]) < 2 * RADIUS  # a bound, and a useful one


def test_fused_point_filter_keeps_every_point_within_tolerance():
    # silhouettes one pixel larger than the sampled ones, as conservative ones are
    cams = _cameras()
    scene = Sphere(CENTRE, RADIUS)
    sils = [cv2.dilate(scene.silhouette(c).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0 for c in cams]
    hull = visual_hull(cams, sils, LO, HI, HullOptions(voxel_mm=1.0))
    rng = np.random.default_rng(1)
    d = rng.normal(size=(50_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    tol = 2.0
    near_surface = CENTRE + (RADIUS + rng.uniform(-3, tol, len(d)))[:, None] * d
    assert hull.contains(near_surface, tol).all()
    floaters = CENTRE + (RADIUS + rng.uniform(tol + 8, 25, len(d)))[:, None] * d
    assert hull.contains(floaters, tol).mean() < 0.02


def test_border_cut_silhouette_keeps_what_its_camera_cannot_see():
    scene = Sphere(CENTRE, RADIUS)
    cams = _cameras()
    # a close-up: the sphere fills the frame and runs off every side of it
    close = ring(1, 150.0, 160, 400.0, phase=0.4, target=CENTRE)[0]
    sil = scene.silhouette(close)
    assert sil[0].any() and sil[-1].any() and sil[:, 0].any() and sil[:, -1].any()
    sils = [scene.silhouette(c) for c in cams]
    with_close = visual_hull(cams + [close], sils + [sil], LO, HI, HullOptions(voxel_mm=1.0))
    without = visual_hull(cams, sils, LO, HI, HullOptions(voxel_mm=1.0))
    assert with_close.border_cut[-1] and not any(with_close.border_cut[:-1])
    rng = np.random.default_rng(2)
    d = rng.normal(size=(20_000, 3))
    surface = CENTRE + RADIUS * d / np.linalg.norm(d, axis=1, keepdims=True)
    assert with_close.field(surface).min() >= -1.0
    # nothing the close camera does not see changes: the hull is the same there
    pts = rng.uniform(-60, 60, (100_000, 3))
    uv, z = close.project(pts)
    unseen = (z <= 0) | (uv[:, 0] < 0) | (uv[:, 1] < 0) | (uv[:, 0] > close.width) | (uv[:, 1] > close.height)
    assert unseen.sum() > 50_000
    a, b = with_close.field(pts[unseen]), without.field(pts[unseen])
    assert np.array_equal(a > 0, b > 0)
    verts, faces = with_close.mesh()
    assert edges_shared_twice(faces)


def test_min_views_and_no_silhouettes_bound_the_seen_volume():
    cams = ring(4, 400.0, 160, 400.0)
    hull = visual_hull(cams, [None] * 4, LO, HI, HullOptions(voxel_mm=2.0, min_views=2))
    pts = np.random.default_rng(3).uniform(-70, 70, (50_000, 3))
    in_frame = np.zeros(len(pts), int)
    for cam in cams:
        uv, z = cam.project(pts)
        in_frame += (z > 0) & (uv[:, 0] >= 0) & (uv[:, 1] >= 0) & (uv[:, 0] <= 160) & (uv[:, 1] <= 160)
    f = hull.field(pts)
    assert np.all(f[in_frame < 2] <= 0)
    inside_box = np.all((pts > LO + 3) & (pts < HI - 3), axis=1)
    assert np.all(f[(in_frame >= 3) & inside_box] > 0) or (f[(in_frame >= 3) & inside_box] > 0).mean() > 0.99


def test_bad_inputs_are_named():
    cams = ring(2, 400.0, 160, 400.0)
    with pytest.raises(ValueError, match="silhouette"):
        visual_hull(cams, [np.ones((10, 10), bool), None], LO, HI)
    with pytest.raises(ValueError, match="empty"):
        visual_hull(cams, [None, None], HI, LO)
    with pytest.raises(ValueError, match="min_views"):
        visual_hull(cams, [None, None], LO, HI, HullOptions(min_views=0))


def test_trim_mesh_and_hull_ply(sphere_hull, tmp_path):
    from colmap_bridge.meshio import read_mesh
    from colmap_bridge.volume.uses import trim_mesh, write_hull_mesh

    cams, hull = sphere_hull
    # a mesh of the sphere plus a floating bubble well outside it
    x = np.linspace(-1.2, 1.2, 25)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    v, f = march_grid(1 - np.sqrt(X**2 + Y**2 + Z**2), np.full(3, -1.2), x[1] - x[0])
    sphere_v = CENTRE + v * (RADIUS - 0.5)
    bubble_v = CENTRE + np.array([0.0, 0.0, 58.0]) + v * 5.0
    verts = np.vstack([sphere_v, bubble_v])
    faces = np.vstack([f, f + len(v)])
    tv, tf = trim_mesh(hull, verts, faces, tolerance_mm=2.0)
    assert len(tf) == len(f) and np.allclose(tv, sphere_v)
    path = write_hull_mesh(tmp_path / "hull.ply", hull)
    hv, hf = read_mesh(path)
    assert edges_shared_twice(hf) and len(hv) == len(hull.mesh()[0])


@pytest.mark.parametrize("voxel", [2.0, 2.345714425724099, 3.3])
def test_a_hull_that_reaches_the_working_box_is_closed_at_every_dilation(voxel):
    # a few cameras on one side: the hull runs into the working box behind the subject, where the
    # dilated hull's surface is the dilated box; any voxel size (not only binary fractions) closes it
    cams = ring(3, 400.0, 160, 400.0)[:2]
    scene = Sphere(CENTRE, RADIUS)
    hull = visual_hull(cams, [scene.silhouette(c) for c in cams], LO, HI, HullOptions(voxel_mm=voxel))
    for offset in (0.0, 0.5 * hull.tolerance_mm, hull.tolerance_mm):
        _, faces = hull.mesh(offset)
        assert len(faces) and edges_shared_twice(faces), offset


def test_depth_ranges_of_a_hull_cut_by_the_working_box_hold_the_surface():
    # three cameras on one side, default tolerance: the hull runs into the working box behind the
    # sphere, and the dilated hull's mesh must still close there, or a ray's far end stops short
    cams = ring(8, 400.0, 160, 400.0)[:3]
    scene = Sphere(CENTRE, RADIUS)
    hull = visual_hull(cams, [scene.silhouette(c) for c in cams], LO, HI, HullOptions(voxel_mm=2.0))
    _, faces = hull.mesh(hull.tolerance_mm)
    assert edges_shared_twice(faces)
    for cam in cams:
        near, far = hull.depth_ranges(cam)
        u, v = np.meshgrid(np.arange(cam.width) + 0.5, np.arange(cam.height) + 0.5)
        rays = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3) @ np.linalg.inv(cam.K).T
        dist = scene.first_hit(cam.centre, (rays @ cam.R) / np.linalg.norm(rays, axis=1, keepdims=True))
        depth = (dist / np.linalg.norm(rays, axis=1)).reshape(near.shape)
        seen = np.isfinite(depth)
        assert np.all(near[seen] <= depth[seen]) and np.all(depth[seen] <= far[seen])
