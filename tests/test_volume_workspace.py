"""The volume stages on a dense workspace: the hull of the small synthetic capture and its depth bounds."""
import shutil

import numpy as np

from colmap_bridge.workspace import DenseWorkspace
from colmap_bridge.volume import HullOptions
from colmap_bridge.volume.workspace import pinhole, read_depth_bounds, workspace_hull, write_depth_bounds
from samples.synthetic import Ellipsoid


def test_workspace_hull_holds_the_subject_and_bounds_each_pixel(small_workspace, tmp_path):
    ws = DenseWorkspace(shutil.copytree(small_workspace.workspace, tmp_path / "ws"))  # the fixture is shared
    names = ws.stereo_images
    hull, sils = workspace_hull(ws, names, options=HullOptions(voxel_mm=2.0))
    assert all(s is not None and s.any() for s in sils.values())
    scene = Ellipsoid()
    d = np.random.default_rng(0).normal(size=(20_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    surface = np.asarray(scene.centre) + d * np.asarray(scene.axes)
    front = surface[surface[:, 2] > 20]  # what the rig sees (the working box comes from its sparse points)
    assert hull.field(front).min() >= -hull.voxel_mm
    write_depth_bounds(ws, hull, names[:1], max_image_size=320)
    near, far = read_depth_bounds(ws, names[0])
    view = ws.matching_view(names[0], 320)
    assert near.shape == (view.height, view.width)
    # the ray through each pixel (dense maps' convention: integer pixel coordinates) hits the subject
    # inside its bounds
    cam = pinhole(view)
    rows, cols = np.mgrid[0:view.height, 0:view.width]
    rays = np.stack([cols, rows, np.ones_like(cols)], -1).reshape(-1, 3).astype(float) @ np.linalg.inv(view.K).T
    t = scene.intersect(cam.centre, rays @ cam.R)
    depth = t.reshape(near.shape)  # rays have z = 1
    hit = np.isfinite(depth)
    assert hit.sum() > 1000
    assert np.all(near[hit] <= depth[hit]) and np.all(depth[hit] <= far[hit])
    # a bound, and tighter than the subject's depth (a 190 mm deep ellipsoid) on most pixels
    assert np.median((far - near)[hit]) < 190
    assert read_depth_bounds(ws, names[1]) is None


def test_without_sparse_points_the_rig_volume_bounds_the_hull_and_the_hull_the_matcher(small_workspace, tmp_path):
    """A textureless subject gives no sparse points: the rig report's working volume bounds the hull,
    and the hull's depth bounds give PatchMatch the range the sparse points would have."""
    import pycolmap

    from colmap_bridge.mvs.patchmatch import PatchMatchOptions, patch_match
    from colmap_bridge.volume.stage import HullStageOptions, run_hull_stage

    ws = DenseWorkspace(shutil.copytree(small_workspace.workspace, tmp_path / "ws"))
    rec = pycolmap.Reconstruction(str(ws.path / "sparse"))
    for pid in list(rec.points3D):
        rec.delete_point3D(pid)
    rec.write(str(ws.path / "sparse"))
    ws = DenseWorkspace(ws.path)
    assert len(ws.reconstruction.points3D) == 0
    name = ws.stereo_images[0]
    stats = run_hull_stage(ws, tmp_path, HullStageOptions(), max_image_size=128)
    assert stats["silhouettes"] == len(ws.stereo_images)
    scene = Ellipsoid()
    d = np.random.default_rng(0).normal(size=(5_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    front = np.asarray(scene.centre) + d * np.asarray(scene.axes)
    front = front[front[:, 2] > 20]
    from colmap_bridge.volume.stage import load_workspace_hull

    assert load_workspace_hull(ws).field(front).min() >= -stats["voxel_mm"]
    patch_match(ws.path, PatchMatchOptions(max_image_size=128, num_iterations=2, geom_consistency=False),
                images=[name])
    depth = ws.read_map(name, "photometric")
    near, far = read_depth_bounds(ws, name)
    got = depth > 0
    assert got.sum() > 500 and np.all((depth[got] >= near[got]) & (depth[got] <= far[got]))


def test_maps_clipped_to_the_hull_lose_floaters_not_the_surface(small_workspace, tmp_path):
    """What seed-and-grow's run does after growing (mvs/registry.py): depths outside the hull's
    bounds go, the true surface stays. Here on maps of the true depth with floaters added."""
    from colmap_bridge.mvs.bounds import clip_to_hull
    from colmap_bridge.mvs.seedgrow.outputs import KIND
    from colmap_bridge.volume.stage import HullStageOptions, run_hull_stage
    from samples.standin import ellipsoid_truth

    ws = DenseWorkspace(shutil.copytree(small_workspace.workspace, tmp_path / "ws"))
    size = 256
    run_hull_stage(ws, tmp_path, HullStageOptions(), max_image_size=size)
    truth = ellipsoid_truth(Ellipsoid())
    names = ws.stereo_images[:2]
    floaters = {}
    for i, name in enumerate(names):
        depth = truth(ws.matching_view(name, size))[0].astype(np.float32)
        rng = np.random.default_rng(i)
        seen = np.argwhere(depth > 0)
        pick = seen[rng.choice(len(seen), 300, replace=False)]
        depth[pick[:, 0], pick[:, 1]] *= 0.8  # 150 mm or so towards the camera: between it and the subject
        floaters[name] = pick
        ws.write_map(name, KIND, depth)
        ws.write_map(name, KIND, np.zeros(depth.shape + (3,), np.float32), "normal")
    assert clip_to_hull(ws, list(ws.stereo_images), KIND) == 600
    for name in names:
        depth = ws.read_map(name, KIND)
        true_depth = truth(ws.matching_view(name, size))[0]
        pick = floaters[name]
        assert np.all(depth[pick[:, 0], pick[:, 1]] == 0)
        rest = (true_depth > 0)
        rest[pick[:, 0], pick[:, 1]] = False
        assert np.all(depth[rest] == np.float32(true_depth[rest]))  # every true depth kept


def test_hull_bounds_narrow_the_images_range_and_never_widen_it():
    """A one-sided rig's hull ends far behind the subject (at the working box): its range must not
    replace a tighter one the image has, which widened PatchMatch's search and made its wrong
    depths commoner (mvs/bounds.py); where the image has no range the hull gives it one."""
    from colmap_bridge.mvs.bounds import DepthBounds

    near = np.full((4, 5), 700.0)
    far = np.full((4, 5), 900.0)  # the hull's back: the working box
    near[0, 0] = far[0, 0] = 0.0  # a ray that misses the hull
    near[1, 1] = 690.0
    b = DepthBounds(near, far)
    active = np.ones((4, 5), bool)
    got, lo, hi = b.narrow(active, 680.0, 800.0, fixed=False)
    assert not got[0, 0] and got.sum() == 19
    assert (lo, hi) == (690.0, 800.0)  # the hull's near side, the image's far side
    assert b.narrow(active, None, None, fixed=False)[1:] == (690.0, 900.0)
    # an own guess the hull misses altogether was wrong: the hull's range; a user's range: nothing
    assert b.narrow(active, 100.0, 200.0, fixed=False)[1:] == (690.0, 900.0)
    assert not b.narrow(active, 100.0, 200.0, fixed=True)[0].any()
    # random starts land inside both the pixel's hull range and the image's range
    depth = np.where(got, np.linspace(lo, hi, 20).reshape(4, 5), 0.0)
    b.spread(depth, lo, hi)
    assert depth[0, 0] == 0.0
    d = depth[got]
    assert d.min() >= lo and d.max() <= hi and np.all(d >= near[got]) and np.all(d <= far[got])
    assert np.ptp(d) > 50  # spread over the range, not piled on a bound
