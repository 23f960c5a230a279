"""Seed-and-grow matcher: rectification, legacy parameters, accuracy against the sample's ground
truth beside PatchMatch, the checks' effect on outliers, outputs, restarts and the CLI."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from colmap_bridge import import_rig
from colmap_bridge.calibration.camera import CalibratedCamera
from colmap_bridge.cli import main as cli
from colmap_bridge.workspace.maps import map_path, read_map
from colmap_bridge.errors import BridgeError
from colmap_bridge.evaluate.covisibility import covisible
from colmap_bridge.evaluate.metrics import score_depth
from colmap_bridge.evaluate.raster import rasterize
from colmap_bridge.evaluate.workspace_depth import workspace_ground_truth
from colmap_bridge.meshio import read_mesh, read_ply
from colmap_bridge.mvs.patchmatch import patch_match
from colmap_bridge.mvs.seedgrow import LEGACY_NAMES, SeedGrowOptions, match_frame, read_parameter_file, seed_grow
from colmap_bridge.mvs.seedgrow.rectify import rectify
from colmap_bridge.mvs.seedgrow.views import WorkspaceViews
from samples.generator.ground_truth import ensure_ground_truth

SAMPLE = Path(__file__).resolve().parents[1] / "samples" / "face_rig"


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    """The sample workspace with seed-and-grow maps (defaults) and the ground-truth mesh."""
    ws = tmp_path_factory.mktemp("sg") / "ws"
    import_rig(SAMPLE, ws)
    result = seed_grow(ws)
    return ws, result, ensure_ground_truth(SAMPLE) / "ground_truth" / "frame_000" / "mesh.ply"


@pytest.fixture(scope="module")
def truth(sample):
    ws, _, mesh = sample
    return workspace_ground_truth(ws, mesh)


def _pair_mask(views, truth, job):
    a, b = views.image_name(job.frame, job.ref), views.image_name(job.frame, job.tgt)
    cam, gt = truth[a]
    return a, gt, covisible(cam, gt, [truth[b]])


def test_rectified_pair_has_vertical_epipolar_lines(sample):
    ws, _, _ = sample
    views = WorkspaceViews(ws)
    points = np.array([p.xyz for p in views.rec.points3D.values()])
    for job in views.jobs():
        pair = rectify(views.view(job.frame, job.ref), views.view(job.frame, job.tgt))
        uv_ref, z_ref = pair.project_ref(points)
        uv_tgt, z_tgt = pair.project_tgt(points)
        # the same column in both images, rows apart by exactly the disparity of the depth
        assert np.abs(uv_ref[:, 0] - uv_tgt[:, 0]).max() < 1e-6
        assert np.allclose(uv_ref[:, 1] - uv_tgt[:, 1], pair.disparity_of_depth(z_ref), atol=1e-6)
        assert np.allclose(z_ref, z_tgt, atol=1e-6)
        assert pair.baseline == pytest.approx(200.0, rel=1e-6)  # the sample's pods
        # content check: patches around each sparse point's two projections correlate, and stop
        # correlating when the target is read two rows off
        from colmap_bridge.mvs.seedgrow.kernels import ncc_at

        valid = np.ones(pair.shape, bool)
        x, y = np.round(uv_ref[:, 0]).astype(int), np.round(uv_ref[:, 1]).astype(int)
        s = y - uv_tgt[:, 1]  # disparity of the rounded reference pixel, same column
        ok = (x > 20) & (y > 20) & (x < pair.shape[1] - 20) & (y < pair.shape[0] - 20)
        ok &= (uv_tgt[:, 1] > 20) & (uv_tgt[:, 1] < pair.shape[0] - 20)
        at = [ncc_at(pair.ref_image, pair.tgt_image, valid, valid, x[i], y[i], s[i], 0.0, 0.0, 4, 2, 0.0, -1.0)
              for i in np.nonzero(ok)[0]]
        off = [ncc_at(pair.ref_image, pair.tgt_image, valid, valid, x[i], y[i], s[i] + 2, 0.0, 0.0, 4, 2, 0.0, -1.0)
               for i in np.nonzero(ok)[0]]
        assert np.median(at) > 0.8 and np.median(at) > np.median(off) + 0.15, (np.median(at), np.median(off))


def test_legacy_parameter_file(tmp_path):
    defaults = SeedGrowOptions()
    # no seed box by default (seeds on the pixel lattice over each image's depth range); a box that
    # names one bound has the legacy +-300 mm for the others
    assert defaults.seed_box() is None and (defaults.seedspacing, defaults.fixedpatchdiameter) == (80, 16)
    assert (defaults.adaptive, defaults.precisionlimit, defaults.maxskewerror) == (0.85, 0.35, 0.35)
    assert (defaults.seedchi2sigmalimit, defaults.growchi2sigmalimit) == (200, 1000)
    par = tmp_path / "stereo.par"
    par.write_text("# legacy stereo parameters\nseed_xmin -150\nseed_xmax = 150\nseedspacing: 40 ; finer\n"
                   "fixedpatchdiameter 20\nadaptive 0.9\nmaxedgelen 3.0\n\nGROWCHI2SIGMALIMIT 800\n")
    options = read_parameter_file(par)
    assert (options.seed_xmin, options.seed_xmax, options.seedspacing) == (-150, 150, 40)
    assert (options.fixedpatchdiameter, options.adaptive, options.growchi2sigmalimit) == (20, 0.9, 800)
    lo, hi = options.seed_box()
    assert list(lo) == [-150, -300, -300] and list(hi) == [150, 300, 300]  # unnamed bounds: the legacy box
    assert set(LEGACY_NAMES) <= {f.name for f in dataclasses.fields(SeedGrowOptions)}
    for text, field in (("seedspacig 40\n", "seedspacig"), ("seedspacing forty\n", "seedspacing"),
                        ("seed_xmin 400\n", "seed_xmin")):
        par.write_text(text)
        with pytest.raises(BridgeError) as err:
            read_parameter_file(par)
        assert str(par) in str(err.value) and field in str(err.value)


def test_depth_maps_match_the_ground_truth_and_beat_patchmatch(sample, truth):
    """Issue 5's bar over the surface both cameras of a pair see: median <= 0.08 mm, coverage
    >= 95 %, and no worse than PatchMatch where both give a depth."""
    ws, _, _ = sample
    views = WorkspaceViews(ws)
    firsts = [views.image_name(j.frame, j.ref) for j in views.jobs()]
    patch_match(ws, images=firsts)
    for job in views.jobs():
        name, gt, mask = _pair_mask(views, truth, job)
        sg = read_map(map_path(ws, name, "seedgrow"))
        pm = read_map(map_path(ws, name, "geometric"))
        scores = score_depth(sg, gt, mask=mask)
        covered = ((sg > 0) & mask).sum() / mask.sum()
        assert scores.median_abs_mm <= 0.08 and covered >= 0.95, (name, scores, covered)
        both = mask & (sg > 0) & (pm > 0)
        assert np.median(np.abs(sg - gt)[both]) <= np.median(np.abs(pm - gt)[both]), name
        # the second camera's map (inverted from the first's) is as good
        tgt = views.image_name(job.frame, job.tgt)
        cam_b, gt_b = truth[tgt]
        scores_b = score_depth(read_map(map_path(ws, tgt, "seedgrow")), gt_b, mask=covisible(cam_b, gt_b, [truth[name]]))
        assert scores_b.median_abs_mm <= 0.08 and scores_b.valid_within_pct >= 92, (tgt, scores_b)


def test_second_camera_map_covers_the_surface_the_first_covers(sample, truth):
    """The second camera's map is the first camera's rasterised into it: every surface point the
    first camera's map holds (within 1 mm of the truth) that the second camera sees has a depth
    in the second camera's map, within 1 mm, almost everywhere (the misses: the map's edge, where
    the two cameras' pixels do not line up, and pixels without a normal)."""
    ws, _, _ = sample
    views = WorkspaceViews(ws)
    for job in views.jobs():
        a, b = views.image_name(job.frame, job.ref), views.image_name(job.frame, job.tgt)
        (cam_a, gt_a), (cam_b, gt_b) = truth[a], truth[b]
        sg_a, sg_b = read_map(map_path(ws, a, "seedgrow")), read_map(map_path(ws, b, "seedgrow"))
        right_a = (sg_a > 0) & (gt_a > 0) & (np.abs(sg_a - gt_a) <= 1.0)
        covered = covisible(cam_b, gt_b, [(cam_a, np.where(right_a, gt_a, 0))])
        got = covered & (sg_b > 0) & (np.abs(sg_b - gt_b) <= 1.0)
        # measured 99.21 / 99.05 % (the map inverted without the stretched surface: 98.77 / 98.48 %)
        assert got.sum() >= 0.99 * covered.sum(), (b, got.sum() / covered.sum())


def test_inverted_map_interpolates_one_surface_only():
    """invert_surface on synthetic columns: a ramp the target sees stretched (1.5 px more disparity
    per row, beyond the 1 px growth step) is filled between its samples; a depth jump and a hole
    are not bridged; where two surfaces cover a target row the nearer wins; and where every step is
    within the limit it is invert_visible's map bit for bit."""
    from colmap_bridge.mvs.seedgrow import kernels
    h = 100
    d = np.full((h, 3), np.nan)
    d[5:25, 0] = 5.0 - 1.5 * np.arange(20)           # stretched ramp: target rows 0, 2.5, 5, ... 47.5
    d[5:20, 1], d[20:35, 1] = 10.0, 30.0              # jump of 20 px: target rows -5..9 (far), -10..4 (near)
    d[5:15, 2], d[16:30, 2] = 10.0, 10.0              # a hole at reference row 15 (target row 5)
    out = np.full(d.shape, np.nan)
    kernels.invert_surface(d, 1.0, out)
    rows = np.nonzero(np.isfinite(out[:, 0]))[0]
    t = np.arange(5, 25) - d[5:25, 0]
    assert np.array_equal(rows, np.arange(0, 48))  # every row between the samples, no gaps
    assert np.allclose(np.interp(rows, t, d[5:25, 0]), out[rows, 0])
    # the jump is not interpolated and the near surface wins where both cover a row
    assert np.all(out[0:5, 1] == 30.0) and np.all(out[5:10, 1] == 10.0) and not np.isfinite(out[10:, 1]).any()
    assert not np.isfinite(out[5, 2]) and np.isfinite(out[4, 2]) and np.isfinite(out[6, 2])
    # identical to invert_visible on a map of small steps
    rng = np.random.default_rng(0)
    smooth = 20 + np.cumsum(rng.uniform(-0.9, 0.9, (h, 8)), 0)
    smooth[rng.random(smooth.shape) < 0.1] = np.nan
    a, b, nc = np.full(smooth.shape, np.nan), np.full(smooth.shape, np.nan), np.full(smooth.shape, np.nan)
    kernels.invert_surface(smooth, 1.0, a)
    kernels.invert_visible(smooth, np.ones_like(smooth), b, nc)
    assert np.array_equal(np.isfinite(a), np.isfinite(b)) and np.array_equal(a[np.isfinite(a)], b[np.isfinite(b)])


def _rect_outliers(states, mesh, shared_only: bool) -> int:
    """Points off the true surface by more than 1 mm (or where it has none), in each pair's
    rectified frame; ``shared_only``: only where the other pair's reference camera sees the surface."""
    v, f = read_mesh(mesh)
    total = 0
    for state in states:
        pair = state.pair
        h, w = pair.shape
        K, R = pair.K, pair.rect_from_world

        def depth_from(centre, rot=R, kk=K, hh=h, ww=w):
            cam = CalibratedCamera(name="rect", width=ww, height=hh, fx=kk[0, 0], fy=kk[1, 1], cx=kk[0, 2],
                                   cy=kk[1, 2], rotation=rot, translation=-rot @ centre)
            return cam, rasterize(cam, v, f, pixel_offset=0.0)[0]

        cam, gt = depth_from(pair.ref.centre)
        bad = np.isfinite(state.z) & ((gt == 0) | (np.abs(np.nan_to_num(state.z) - gt) > 1.0))
        if shared_only:
            other = next(s for s in states if s is not state).pair
            o = depth_from(other.ref.centre, other.rect_from_world, other.K, *other.shape)
            bad &= covisible(cam, np.where(gt > 0, gt, np.nan_to_num(state.z)), [o])
        total += int(bad.sum())
    return total


def test_cross_pair_check_and_chi_squared_remove_outliers(sample):
    ws, _, mesh = sample
    views = WorkspaceViews(ws)
    default = match_frame(views, "000")
    no_cross = match_frame(views, "000", SeedGrowOptions(cross_check=False))
    no_chi2 = match_frame(views, "000", SeedGrowOptions(chi2_check=False))
    # the cross-pair check acts where both pairs see the surface; the chi-squared test everywhere
    with_all, without_cross = _rect_outliers(default, mesh, True), _rect_outliers(no_cross, mesh, True)
    assert without_cross > 1.15 * with_all + 20, (with_all, without_cross)
    with_all, without_chi2 = _rect_outliers(default, mesh, False), _rect_outliers(no_chi2, mesh, False)
    assert without_chi2 > 1.5 * with_all + 100, (with_all, without_chi2)


def test_outputs_are_colmap_maps_with_normals_confidence_and_ply(sample):
    ws, result, _ = sample
    views = WorkspaceViews(ws)
    for job in views.jobs():
        for cam in (job.ref, job.tgt):
            name = views.image_name(job.frame, cam)
            depth = read_map(map_path(ws, name, "seedgrow"))
            normal = read_map(map_path(ws, name, "seedgrow", "normal"))
            conf = read_map(map_path(ws, name, "seedgrow", "confidence"))
            view = views.view(job.frame, cam)
            assert depth.shape == normal.shape[:2] == conf.shape == view.image.shape
            valid = depth > 0
            assert valid.mean() > 0.15
            assert np.allclose(np.linalg.norm(normal[valid], axis=1), 1, atol=1e-4)
            assert np.all(conf[valid] > 0) and np.all(conf <= 1) and np.all(conf[~valid] == 0)
            # normals face the camera: against the viewing ray of their pixel
            rows, cols = np.nonzero(valid)
            rays = np.stack([cols, rows, np.ones_like(cols)], 1) @ np.linalg.inv(view.K).T
            assert np.mean(np.sum(rays * normal[valid], 1) < 0) > 0.999
        ply = read_ply(ws / "stereo" / "seedgrow" / f"{job.frame}_{job.ref}_{job.tgt}.ply")["vertex"]
        assert len(ply["x"]) == result.pairs[job.label]["points"]
        assert {"red", "green", "blue", "confidence"} <= set(ply)


def test_reruns_skip_finished_frames_and_are_deterministic(small_workspace, tmp_path):
    import shutil

    ws = tmp_path / "ws"
    shutil.copytree(small_workspace.workspace, ws)
    first = seed_grow(ws)
    assert first.frames_done and not first.frames_skipped
    names = sorted((ws / "stereo").rglob("*.seedgrow.bin"))
    assert len(names) == 3 * 4  # depth, normal, confidence for the four stereo cameras
    before = {p: p.read_bytes() for p in names}
    again = seed_grow(ws)
    assert again.frames_skipped == first.frames_done and not again.frames_done
    forced = seed_grow(ws, force=True)
    assert forced.frames_done == first.frames_done
    assert all(p.read_bytes() == data for p, data in before.items())  # same inputs, same bytes
    changed = seed_grow(ws, SeedGrowOptions(seedspacing=60))
    assert changed.frames_done == first.frames_done  # other options: redone


def test_growth_in_tiles_is_the_same_on_any_number_of_cores_and_crosses_tile_borders(small_workspace, monkeypatch):
    """Tiles grow in parallel threads and numba's threads, each writing only its own pixels: one
    core gives the same bits as all of them. Growth carried across tile borders round by round
    covers what one best-first growth over the whole image covers, at the same disparities, even
    with tiles much smaller than the spacing of the seeds that survive."""
    import numba

    from colmap_bridge.mvs.seedgrow import matcher

    views = WorkspaceViews(small_workspace.workspace)
    frame = views.jobs()[0].frame
    tiled = match_frame(views, frame)
    monkeypatch.setattr(matcher.os, "cpu_count", lambda: 1)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        one_core = match_frame(views, frame)
    finally:
        numba.set_num_threads(threads)
    for a, b in zip(tiled, one_core):
        assert np.array_equal(a.z, b.z, equal_nan=True)
        assert a.stats["left_right_removed"] == b.stats["left_right_removed"]
    whole = match_frame(views, frame, SeedGrowOptions(grow_tile=0))
    small = match_frame(views, frame, SeedGrowOptions(grow_tile=24))
    for w, t in zip(whole, small):
        both = np.isfinite(w.z) & np.isfinite(t.z)
        grown_w, grown_t = np.isfinite(w.z).sum(), np.isfinite(t.z).sum()
        # a tile the hand-over across borders missed would lack its points by the thousand
        assert abs(grown_t - grown_w) <= 0.02 * grown_w, (grown_w, grown_t)
        assert both.sum() >= 0.97 * grown_w, (both.sum(), grown_w)
        assert np.median(np.abs(w.z - t.z)[both]) <= 1e-3


def test_cli_seed_grow_and_bad_input(small_workspace, tmp_path, capsys):
    import shutil

    ws = tmp_path / "ws"
    shutil.copytree(small_workspace.workspace, ws)
    assert cli(["seed-grow", str(ws), "-q", "--set", "seedspacing=60"]) == 0
    assert "kept" in capsys.readouterr().out
    assert cli(["seed-grow", str(ws), "-q", "--set", "seedspacig=60"]) == 2
    assert "seedspacig" in capsys.readouterr().err
    par = tmp_path / "bad.par"
    par.write_text("precisionlimit lots\n")
    assert cli(["seed-grow", str(ws), "-q", "--params", str(par)]) == 2
    err = capsys.readouterr().err
    assert str(par) in err and "precisionlimit" in err and "Traceback" not in err
    assert cli(["seed-grow", str(tmp_path / "nowhere"), "-q"]) == 2
    assert "workspace.json" in capsys.readouterr().err
    assert cli(["seed-grow", str(ws), "-q", "--frames", "999"]) == 2
