"""Fusion of one or two matchers' depth maps, and cleanup, on the small synthetic rig (an ellipsoid
head whose true surface is known exactly). The second matcher is a stand-in (samples/standin.py)."""
import shutil
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from colmap_bridge import load_capture
from colmap_bridge.errors import WorkspaceError
from colmap_bridge.evaluate import sample_surface, score_points
from colmap_bridge.evaluate.raster import visible_faces
from colmap_bridge.fusion import CleanupOptions, CombineOptions, FusionOptions, clean_cloud, fuse, fuse_and_clean
from colmap_bridge.fusion.cleanup import voxel_representatives
from colmap_bridge.fusion.cloud import read_fused, read_vis, write_fused
from colmap_bridge.fusion.sources import SourceMaps, combine
from colmap_bridge.mvs.patchmatch import PatchMatchOptions, patch_match
from colmap_bridge.workspace import DenseWorkspace
from samples.standin import StandIn, ellipsoid_truth, write_standin_maps
from samples.synthetic import Ellipsoid

from .fixtures.meshes import ellipsoid_mesh

SIZE = 320  # half the small capture's 640x512
# mm: at this size a pixel spans 1.2 mm of surface, so fused points are that far apart and ground
# truth within 1 mm of one is a matter of sampling; 0.1 px of disparity is about 0.5 mm of depth
TOL = 2.0
BOTH = ("patchmatch", "seedgrow")


@pytest.fixture(scope="module")
def truth(small_capture):
    v, f = ellipsoid_mesh(Ellipsoid())
    rig = load_capture(small_capture).rig
    seen = {c.name: visible_faces(c, v, f) for c in rig.stereo_cameras}
    views = np.sum(list(seen.values()), axis=0)
    one_pair = np.zeros(len(f), bool)
    for p in rig.pairs:
        one_pair |= (views == 2) & seen[p.reference] & seen[p.source]
    return v, f, views, one_pair


@pytest.fixture(scope="module")
def matched(small_workspace, tmp_path_factory):
    ws = shutil.copytree(small_workspace.workspace, tmp_path_factory.mktemp("fusion") / "ws")
    patch_match(ws, PatchMatchOptions(max_image_size=SIZE))
    write_standin_maps(ws, ellipsoid_truth(Ellipsoid()), StandIn(noise_mm=0.15))
    return ws


def _score(cloud, truth):
    v, f, views, _ = truth
    return score_points(cloud.xyz, v, f, tolerance_mm=TOL, gt_visible_faces=views >= 2)


def _kept(cloud, truth, tol=TOL):
    """% of the surface only one vertical pair sees that has a fused point within tol."""
    v, f, _, one_pair = truth
    samples, _ = sample_surface(v, f[one_pair], tol / 3, seed=0)
    d, _ = cKDTree(cloud.xyz).query(samples)
    return 100 * float(np.mean(d <= tol))


@pytest.fixture(scope="module")
def clouds(matched):
    opts = FusionOptions(max_image_size=SIZE)
    return {m: fuse_and_clean(matched, m, opts) for m in (("patchmatch",), ("seedgrow",), BOTH)}


def test_patchmatch_fusion_matches_the_true_surface(clouds, truth):
    cloud, stats = clouds[("patchmatch",)]
    s = _score(cloud, truth)
    # measured: accuracy 0.137 mm, precision 99.9 %, recall 81.7 % (at a quarter of the sample's resolution)
    assert s.accuracy_mm < 0.2 and s.precision_pct > 99 and s.recall_pct > 77, s
    assert stats["fused_points"] > 10000


def test_both_matchers_fuse_in_one_call_and_beat_either_alone(clouds, truth, matched):
    # COLMAP's fusion itself (without the pair-checked pixels fusion/unfused.py brings back): both beat
    # either alone (measured F1 97.9 against 97.5 and 91.7 %)
    opts = replace(FusionOptions(max_image_size=SIZE), keep_pair_checked=False)
    fused_only = {m: _score(fuse_and_clean(matched, m, opts)[0], truth).f1_pct for m in (("seedgrow",), BOTH)}
    fused_only[("patchmatch",)] = _score(clouds[("patchmatch",)][0], truth).f1_pct
    assert fused_only[BOTH] > fused_only[("patchmatch",)] and fused_only[BOTH] > fused_only[("seedgrow",)], fused_only
    # with them (the default) the stand-in's seed-and-grow maps, complete but for noise, cover alone what
    # both do: measured 99.13 against 99.17 %; both must stay level with the better one (0.1 points)
    f1 = {m: _score(c, truth).f1_pct for m, (c, _) in clouds.items()}
    assert f1[BOTH] > f1[("patchmatch",)] and f1[BOTH] > f1[("seedgrow",)] - 0.1, f1
    _, stats = clouds[BOTH]
    # points that pixels of both matchers went into: the twins' maps met inside one fusion
    assert stats["points_with_both"] > 0.3 * stats["fused_points"], stats


def test_single_pair_surface_is_kept_and_colmaps_default_loses_it(matched, clouds, truth):
    assert truth[3].sum() > 200  # the rig does leave surface only one pair sees
    # measured 75.6 % (PatchMatch) and 87.7 % (both) of that surface within 2 mm of a fused point
    assert _kept(clouds[("patchmatch",)][0], truth) > 70
    assert _kept(clouds[BOTH][0], truth) > 82
    # COLMAP's default with one depth map per image: a point of one pair's surface gathers too few
    # pixels. (With two matchers' maps per camera some do reach 5: measured 31 % kept.)
    strict, _ = fuse(matched, ("patchmatch",), FusionOptions(max_image_size=SIZE, min_num_pixels=5))
    assert len(strict) == 0 or _kept(strict, truth) < 5
    assert len(strict) < 0.1 * len(clouds[("patchmatch",)][0])  # measured 6.6 %, all where both pairs overlap


def test_visibility_lists_the_workspace_cameras_that_see_each_point(clouds, matched):
    cloud, _ = clouds[BOTH]
    views = DenseWorkspace(matched).views()
    stereo = {i for i, v in enumerate(views) if "STEREO" in v.name}
    assert set(np.unique(cloud.vis_images).tolist()) == stereo  # indices in sorted-image-id order; no texture camera
    owner = cloud.point_of_each_view()
    assert np.all(np.diff(cloud.vis_offsets) >= 1)
    for i in stereo:
        sel = owner[cloud.vis_images == i]
        d = DenseWorkspace(matched).read_map(views[i].name, "geometric")
        view = views[i].scaled(d.shape[1], d.shape[0])
        uv, z = view.project(cloud.xyz[sel])
        assert np.all(z > 0)
        inside = (uv[:, 0] > -1) & (uv[:, 1] > -1) & (uv[:, 0] < view.width) & (uv[:, 1] < view.height)
        assert inside.mean() > 0.999


def test_confidence_rules():
    depth = np.full((4, 4), 800.0, np.float32)
    normal = np.zeros((4, 4, 3), np.float32)
    normal[..., 2] = -1
    sg_depth = depth.copy()
    sg_depth[0, 0] += 5  # confident and far from PatchMatch: vetoes it
    sg_depth[0, 1] += 5  # unsure: neither vetoes nor survives
    conf = np.full((4, 4), 0.9, np.float32)
    conf[0, 1] = 0.1
    out, stats = combine({"patchmatch": SourceMaps(depth, normal), "seedgrow": SourceMaps(sg_depth, normal, conf)},
                         CombineOptions(min_confidence=0.2, override_confidence=0.6, override_mm=1.0))
    assert out["patchmatch"].depth[0, 0] == 0 and out["patchmatch"].depth[0, 1] == 800
    assert out["seedgrow"].depth[0, 1] == 0 and out["seedgrow"].depth[0, 0] == 805
    assert np.all(out["seedgrow"].normal[0, 1] == 0)
    assert stats["patchmatch_vetoed"] == 1 and stats["seedgrow_low_confidence"] == 1
    assert depth[0, 0] == 800  # inputs untouched


def test_cleanup_removes_outliers_and_orients_normals(clouds, matched, truth):
    cloud, _ = clouds[("patchmatch",)]
    rng = np.random.default_rng(0)
    n_out = 300
    pick = rng.choice(len(cloud), n_out)
    dirty = cloud.select(np.concatenate([np.arange(len(cloud)), pick]))
    # off the surface along its normal (a shift along it would be no outlier)
    off = Ellipsoid().normal(dirty.xyz[len(cloud):]) * rng.choice([-1, 1], (n_out, 1))
    dirty.xyz[len(cloud):] += off * rng.uniform(4, 15, (n_out, 1))
    centres = DenseWorkspace(matched).centres()
    clean, stats = clean_cloud(dirty, centres)
    # the cleanup moves the points it keeps onto their neighbours' surface, so what is left of the planted
    # points is counted as clean points still off the true surface by more than half the least offset
    v, f, _, _ = truth
    surface, _ = sample_surface(v, f, 0.2, seed=0)
    off_truth = cKDTree(surface).query(clean.xyz)[0]
    assert np.sum(off_truth > 2.0) < 0.1 * n_out, stats
    assert stats["outliers_removed"] < n_out + 0.03 * len(cloud)
    true_n = Ellipsoid().normal(clean.xyz)
    angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", clean.normals, true_n), -1, 1)))
    assert np.median(angle) < 4 and np.percentile(angle, 95) < 15  # plane fits, facing out (towards the cameras)


def test_cleanup_keeps_curved_skin_and_moves_points_onto_their_neighbours_surface():
    """A nose-tip-sized sphere (radius 12 mm) sampled 0.3 mm apart with 0.03 mm noise along the normal,
    and 0.5 % of the points planted 0.6-3 mm off it: the planted ones go, the curved true surface stays
    (a plane through 24 neighbours stands 0.1 mm off a 12 mm sphere: three times the noise), and what
    stays lies closer to the surface than before (the neighbours' fit averages the noise out)."""
    from colmap_bridge.fusion.cloud import FusedCloud

    rng = np.random.default_rng(3)
    radius, n = 12.0, 20000
    dirs = rng.normal(size=(n, 3))
    dirs[:, 2] = np.abs(dirs[:, 2])  # the half facing the camera
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dist = radius + rng.normal(0, 0.03, n)
    planted = rng.random(n) < 0.005
    dist[planted] += rng.uniform(0.6, 3.0, planted.sum()) * rng.choice([-1, 1], planted.sum())
    cloud = FusedCloud(dirs * dist[:, None], dirs.copy(), np.full((n, 3), 128, np.uint8),
                       np.arange(n + 1, dtype=np.int64), np.zeros(n, np.uint32))
    clean, stats = clean_cloud(cloud, np.array([[0.0, 0.0, 1000.0]]))
    err = np.abs(np.linalg.norm(clean.xyz, axis=1) - radius)
    assert np.sum(err > 0.5) < 0.1 * planted.sum(), stats
    assert stats["outliers_removed"] < planted.sum() + 0.01 * n, stats
    assert np.mean(err) < 0.7 * np.mean(np.abs(dist[~planted] - radius)), (np.mean(err), stats)


def test_voxel_grid_keeps_one_point_per_voxel(clouds, matched):
    cloud, _ = clouds[("patchmatch",)]
    centres = DenseWorkspace(matched).centres()
    coarse, stats = clean_cloud(cloud, centres, CleanupOptions(outlier_neighbours=0, voxel_mm=3.0))
    keys = np.floor(coarse.xyz / 3.0).astype(np.int64)
    assert len(np.unique(keys, axis=0)) == len(coarse) < 0.5 * len(cloud)
    assert len(voxel_representatives(cloud.xyz, 3.0)) == len(coarse) and stats["voxel_removed"] > 0
    assert np.all(np.diff(coarse.vis_offsets) >= 1)


def test_fusion_is_deterministic_and_files_round_trip(matched, clouds, tmp_path):
    again, _ = fuse_and_clean(matched, ("patchmatch",), FusionOptions(max_image_size=SIZE))
    first, _ = clouds[("patchmatch",)]
    assert np.array_equal(again.xyz, first.xyz) and np.array_equal(again.vis_images, first.vis_images)
    write_fused(tmp_path / "f.ply", first)
    back = read_fused(tmp_path / "f.ply")
    assert np.allclose(back.xyz, first.xyz, atol=1e-4) and np.array_equal(back.vis_offsets, first.vis_offsets)
    data = (tmp_path / "f.ply.vis").read_bytes()
    (tmp_path / "f.ply.vis").write_bytes(data[:-4])
    with pytest.raises(WorkspaceError, match="f.ply.vis"):
        read_vis(tmp_path / "f.ply.vis", len(first))


def test_fusion_options_reach_colmap():
    o = replace(FusionOptions(), min_num_pixels=3, max_reproj_error=1.5).colmap()
    assert o.min_num_pixels == 3 and o.max_reproj_error == 1.5 and FusionOptions().colmap().min_num_pixels == 2


def test_pair_checked_pixels_without_a_partner_map_come_back_on_the_true_surface(matched, truth, tmp_path):
    """Surface only one pair sees, where the partner's map holds nothing (its pixel shows a neighbouring
    point or a hole, as beside a self-occlusion): fusion alone has no second pixel and drops it; the
    pair's own cross-check (seed-and-grow's) brings it back, on the true surface, and a confident but
    wrong single pixel (a speck) stays out."""
    ws = shutil.copytree(matched, tmp_path / "ws")
    d = DenseWorkspace(ws)
    rng = np.random.default_rng(1)
    for frame, images in d.meta.frames.items():
        for a, b in d.meta.pairs:
            ref, tgt = d.image_name(frame, a), d.image_name(frame, b)
            d.write_map(tgt, "seedgrow", np.zeros_like(d.read_map(tgt, "seedgrow")))  # the partner: nothing
            depth, conf = d.read_map(ref, "seedgrow"), d.read_map(ref, "seedgrow", "confidence")
            speck = (depth > 0) & (rng.random(depth.shape) < 0.01)
            # 8-20 mm: 2-5 pixels of disparity at this size (a pixel spans 1.2 mm of skin, the pair's
            # rays meet at 17 degrees), what the disparity-gradient rule can tell from the surface
            depth[speck] += rng.uniform(8, 20, speck.sum()) * rng.choice([-1, 1], speck.sum())
            conf[speck] = 0.95
            d.write_map(ref, "seedgrow", depth)
            d.write_map(ref, "seedgrow", conf, "confidence")
    opts = FusionOptions(max_image_size=SIZE)
    without, _ = fuse(ws, ("seedgrow",), replace(opts, keep_pair_checked=False))
    restored, stats = fuse(ws, ("seedgrow",), opts)
    assert stats["pair_checked_points"] > 1000, stats
    assert (len(without) == 0 or _kept(without, truth) < 10) and _kept(restored, truth) > 85
    v, f, views, _ = truth
    s = score_points(restored.xyz, v, f, tolerance_mm=TOL, gt_visible_faces=views >= 2)
    assert s.precision_pct > 99.5 and s.accuracy_mm < 0.25, s
