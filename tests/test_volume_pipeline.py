"""The ``hull`` stage in ``reconstruct`` on the small synthetic rig: the hull holds the true surface,
its uses (depth bounds, fused-point filter, mesh trim) lose no true surface, and with every use
switched off the outputs are those of a run without silhouettes. Matching at 256 px to stay fast."""
import shutil
from dataclasses import replace

import cv2
import numpy as np
import pytest

from colmap_bridge import ReconstructOptions, reconstruct
from colmap_bridge.cli import main
from colmap_bridge.evaluate.distance import MeshDistance
from colmap_bridge.fusion.cloud import read_fused
from colmap_bridge.meshio import read_mesh
from colmap_bridge.rig.capture import load_capture
from colmap_bridge.volume.marching import edges_shared_twice
from colmap_bridge.volume.silhouettes import threshold_silhouette
from colmap_bridge.volume.stage import (HullStageOptions, backdrop_visible, frame_silhouettes, load_workspace_hull, read_record,
                                        run_hull_stage, saved_silhouette)
from colmap_bridge.volume.workspace import read_depth_bounds
from colmap_bridge.workspace import DenseWorkspace
from samples.standin import ellipsoid_truth
from samples.synthetic import Ellipsoid

from .fixtures.meshes import ellipsoid_mesh

SIZE = 256
OPTIONS = ReconstructOptions(max_image_size=SIZE, matchers=("patchmatch",), gt=None)
OFF = replace(OPTIONS.hull, bound_depths=False, filter_points=False, trim_mesh=False)


@pytest.fixture(scope="module")
def truth():
    return MeshDistance(*ellipsoid_mesh(Ellipsoid(), 120, 240))


@pytest.fixture(scope="module")
def plain(small_capture, tmp_path_factory):
    out = tmp_path_factory.mktemp("plain") / "out"
    reconstruct(small_capture, out, replace(OPTIONS, hull=replace(OPTIONS.hull, silhouettes="none")))
    return out / "frame_000"


@pytest.fixture(scope="module")
def hulled(small_capture, tmp_path_factory):
    out = tmp_path_factory.mktemp("hulled") / "out"
    result = reconstruct(small_capture, out, OPTIONS)
    return out / "frame_000", result


def test_hull_stage_writes_a_hull_that_holds_the_true_surface(hulled, truth):
    folder, result = hulled
    assert result.frames[0].timings["stages"]["hull"]["ran"]
    ws = DenseWorkspace(folder / "workspace")
    record = read_record(ws)
    assert record["source"] == "threshold" and all(v["silhouette"] for v in record["images"].values())
    hull = load_workspace_hull(ws)
    verts, faces = read_mesh(folder / "hull.ply")
    assert len(faces) > 1000
    # closed also dilated by the tolerance, where it reaches the working box behind the subject: the
    # depth bounds' far ends come from that mesh
    assert edges_shared_twice(hull.mesh(hull.tolerance_mm)[1])
    # what the rig sees of the ellipsoid (the front; the working box comes from its sparse points) is
    # inside the hull, to within a voxel, and the hull's mesh lies around it, not far off it
    scene = Ellipsoid()
    d = np.random.default_rng(0).normal(size=(20_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    surface = np.asarray(scene.centre) + d * np.asarray(scene.axes)
    front = surface[surface[:, 2] > 20]
    assert hull.field(front).min() >= -hull.voxel_mm
    assert np.median(truth.query(verts[verts[:, 2] > 20])) < 10 * hull.voxel_mm


def test_depth_bounds_hold_every_patchmatch_depth(hulled, plain):
    folder, _ = hulled
    truth_of = ellipsoid_truth(Ellipsoid())
    ws = DenseWorkspace(folder / "workspace")
    ws_plain = DenseWorkspace(plain / "workspace")
    skipped = 0
    for name in ws.sources:
        near, far = read_depth_bounds(ws, name)
        depth = ws.read_map(name, "geometric")
        assert near.shape == depth.shape
        got = depth > 0
        assert np.all((depth[got] >= near[got]) & (depth[got] <= far[got]))
        skipped += int((far <= 0).sum())
        # the true surface holds (the bounds come from a hull that contains it) ...
        true_depth = truth_of(ws.matching_view(name, SIZE))[0]
        seen = true_depth > 0
        assert np.all((true_depth[seen] >= near[seen]) & (true_depth[seen] <= far[seen]))
        # ... and PatchMatch with bounds finds as much of it within 1 mm as without them (its random
        # search differs: measured 98.6-100.4 % when written)
        base = ws_plain.read_map(name, "geometric")
        right = lambda d: (d > 0) & seen & (np.abs(d - true_depth) < 1.0)  # noqa: E731
        assert right(depth).sum() >= 0.97 * right(base).sum(), (name, right(depth).sum(), right(base).sum())
    assert skipped > 0  # rays that miss the hull were not matched


def test_filter_and_trim_drop_no_true_surface(hulled, truth):
    folder, _ = hulled
    ws = DenseWorkspace(folder / "workspace")
    hull = load_workspace_hull(ws)
    raw = read_fused(folder / "workspace" / "fused.ply")
    keep = hull.contains(raw.xyz, hull.tolerance_mm)
    dist = truth.query(raw.xyz)
    # no fused point near the true surface is dropped; what is dropped is far from it
    assert np.all(keep[dist <= hull.tolerance_mm])
    assert np.all(dist[~keep] > hull.tolerance_mm)
    # floaters between the cameras and the subject go, true points pushed out by the tolerance stay
    cams = np.array([v.centre for v in ws.stereo_views()])
    floaters = 0.5 * (cams + np.asarray(Ellipsoid().centre))
    assert not hull.contains(floaters, hull.tolerance_mm).any()
    fused = read_fused(folder / "fused.ply")
    assert hull.contains(fused.xyz, hull.tolerance_mm).all()
    verts, _ = read_mesh(folder / "mesh.ply")
    assert hull.contains(verts, hull.tolerance_mm).all()


def test_fused_accuracy_with_the_hull_no_worse(hulled, plain, truth):
    folder, _ = hulled
    on, off = read_fused(folder / "fused.ply"), read_fused(plain / "fused.ply")
    d_on, d_off = truth.query(on.xyz), truth.query(off.xyz)
    # the same true surface, within 2 % of the points, and no more points off it than PatchMatch's
    # random search varies by. While the hull's range replaced the image's own (widening it behind
    # the subject, mvs/bounds.py) this measured 0.19 % beyond 2 mm with bounds against 0.07 %
    # without; with the hull only narrowing it, 0.10 against 0.07 % (14 and 10 of 13,872 points)
    assert (d_on < 0.5).sum() >= 0.98 * (d_off < 0.5).sum()
    assert np.mean(d_on > 2.0) <= np.mean(d_off > 2.0) + 1e-3


def test_every_use_off_gives_the_outputs_of_no_hull(plain, small_capture, tmp_path):
    out = shutil.copytree(plain.parent, tmp_path / "out")
    options = replace(OPTIONS, hull=OFF, force=("patchmatch", "fusion", "cleanup", "mesh"))
    result = reconstruct(small_capture, out, options)
    assert result.frames[0].timings["stages"]["hull"]["ran"]
    for name in ("fused.ply", "fused.ply.vis", "mesh.ply"):
        assert (out / "frame_000" / name).read_bytes() == (plain / name).read_bytes(), name
    assert not (out / "frame_000" / "workspace" / "stereo" / "depth_bounds_maps").exists()


def test_report_shows_each_silhouette_over_its_image(hulled):
    folder, _ = hulled
    import json

    report = json.loads((folder / "report.json").read_text())
    pics = [p for p in report["pictures"] if p.startswith("silhouette ")]
    assert len(pics) == len(DenseWorkspace(folder / "workspace").stereo_images)
    assert report["hull"]["silhouettes"] >= 2


def test_masks_are_undistorted_like_the_images(small_capture, small_workspace, tmp_path):
    ws = DenseWorkspace(shutil.copytree(small_workspace.workspace, tmp_path / "ws"))
    cap = load_capture(small_capture)
    cameras = {c.name: c for c in cap.rig.cameras}
    names = ws.stereo_images
    # masks of the capture's (distorted) images: their own backdrop threshold, in COLMAP's convention
    masks = tmp_path / "masks"
    opts = HullStageOptions(dilate_px=0, erode_px=0)
    for name in names:
        img = cv2.imread(str(small_capture / name), cv2.IMREAD_UNCHANGED)
        sil = threshold_silhouette(img, opts.silhouette_options("threshold"))
        (masks / name).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(masks / f"{name}.png"), sil.astype(np.uint8) * 255)
    from_masks, source = frame_silhouettes(ws, names, replace(opts, mask_dir=str(masks)), cameras)
    assert source == "masks"
    from_images, _ = frame_silhouettes(ws, names, replace(opts, silhouettes="threshold"), cameras)
    for name in names:
        a, b = from_masks[name], from_images[name]
        assert a.shape == b.shape
        iou = (a & b).sum() / (a | b).sum()
        assert iou > 0.98, (name, iou)
        assert (b & ~a).sum() <= 0.003 * b.sum()  # the undistorted mask does not lose the subject


def test_auto_gives_no_silhouette_without_a_dark_backdrop(small_workspace, tmp_path):
    bright = np.full((120, 160, 3), 200, np.uint8)
    bright[40:80, 60:100] = 250
    assert not backdrop_visible(bright, HullStageOptions())
    dark = np.full((120, 160, 3), 8, np.uint8)
    dark[40:80, 60:100] = 200
    assert backdrop_visible(dark, HullStageOptions())
    ws = DenseWorkspace(shutil.copytree(small_workspace.workspace, tmp_path / "ws"))
    # one image without a silhouette: no file for it, the hull still builds from the others
    for name in ws.stereo_images[:1]:
        p = ws.image_path(name)
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(p), np.maximum(img, 200).astype(img.dtype))
    stats = run_hull_stage(ws, tmp_path, HullStageOptions(bound_depths=False))
    assert stats["silhouettes"] == len(ws.stereo_images) - 1
    assert saved_silhouette(ws, ws.stereo_images[0]) is None
    assert (tmp_path / "hull.ply").is_file()


def test_cli_hull_and_bad_options(small_workspace, tmp_path, capsys):
    ws = shutil.copytree(small_workspace.workspace, tmp_path / "ws")
    assert main(["hull", str(ws), "-o", str(tmp_path / "o"), "--max-image-size", "200"]) == 0
    assert (tmp_path / "o" / "hull.ply").is_file()
    name = DenseWorkspace(ws).stereo_images[0]
    assert read_depth_bounds(DenseWorkspace(ws), name)[0].shape[1] == 200
    assert main(["hull", str(ws), "--silhouettes", "masks"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "mask_dir" in err[0]


def test_loading_the_same_hull_again_reuses_it_until_a_file_changes(hulled, tmp_path):
    """Cleanup and meshing both load the frame's hull: the second load of unchanged files is the first's
    hull; a copy of the workspace with one silhouette rewritten builds its own."""
    folder, _ = hulled
    ws = DenseWorkspace(folder / "workspace")
    first = load_workspace_hull(ws)
    assert load_workspace_hull(ws) is first
    assert load_workspace_hull(ws, replace(OPTIONS.hull, min_views=1)) is not first
    copy = tmp_path / "workspace"
    shutil.copytree(folder / "workspace", copy)
    other = DenseWorkspace(copy)
    name = next(iter(read_record(other)["images"]))
    sil = saved_silhouette(other, name)
    sil[: sil.shape[0] // 2] = False  # the top half cut away: a smaller hull
    cv2.imwrite(str(copy / "hull" / "silhouettes" / f"{name}.png"), sil.astype(np.uint8) * 255)
    changed = load_workspace_hull(other)
    assert changed is not first and load_workspace_hull(other) is changed
    assert not np.array_equal(changed._sdf, first._sdf)  # built from the rewritten silhouette
