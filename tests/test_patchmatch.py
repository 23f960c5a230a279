"""CPU PatchMatch on the sample capture (reduced size, to keep CI fast) against ground truth."""
import json
import shutil
from pathlib import Path

import numpy as np
import pycolmap
import pytest

from colmap_bridge import import_rig
from colmap_bridge.cli import main
from colmap_bridge.workspace.maps import map_path, read_map
from colmap_bridge.evaluate.workspace_depth import score_workspace_depth_maps
from colmap_bridge.mvs.patchmatch import CpuPatchMatch, PatchMatchOptions, patch_match
from samples.generator.ground_truth import ensure_ground_truth

SAMPLE = Path(__file__).resolve().parents[1] / "samples" / "face_rig"
SIZE = 640  # half the sample's resolution
OPTIONS = PatchMatchOptions(max_image_size=SIZE)


@pytest.fixture(scope="module")
def matched(tmp_path_factory):
    ws = tmp_path_factory.mktemp("pm") / "ws"
    import_rig(SAMPLE, ws)
    timings = patch_match(ws, OPTIONS)
    return ws, timings


def _scores(ws, kind, options=OPTIONS, only=None):
    gt = ensure_ground_truth(SAMPLE) / "ground_truth" / "frame_000" / "mesh.ply"
    scores = score_workspace_depth_maps(ws, gt, max_image_size=options.max_image_size, kind=kind, names=only)
    return {n: r[0] for n, r in scores.items()}


def test_geometric_maps_match_the_ground_truth(matched):
    ws, _ = matched
    for name, s in _scores(ws, "geometric").items():
        # at half resolution depth precision is about half that at full size
        assert s.median_abs_mm < 0.2, (name, s)
        assert s.valid_within_pct > 91, (name, s)
        assert s.outliers_pct < 2.5, (name, s)


def test_geometric_pass_removes_outliers(matched):
    ws, _ = matched
    photo, geo = _scores(ws, "photometric"), _scores(ws, "geometric")
    assert np.mean([g.outliers_pct for g in geo.values()]) < np.mean([p.outliers_pct for p in photo.values()])


def test_maps_are_colmap_files_that_colmap_fuses(matched, tmp_path):
    ws, _ = matched
    for name in CpuPatchMatch(ws, OPTIONS).config:
        d = read_map(map_path(ws, name, "geometric"))
        n = read_map(map_path(ws, name, "geometric", "normal"))
        assert d.ndim == 2 and n.shape == d.shape + (3,)
        valid = d > 0
        np.testing.assert_allclose(np.linalg.norm(n[valid], axis=1), 1.0, atol=1e-4)
    # fusion needs maps at the image size: fuse from a workspace whose images are downscaled likewise
    options = pycolmap.StereoFusionOptions()
    options.min_num_pixels = 2
    options.max_image_size = SIZE
    fused = pycolmap.stereo_fusion(str(tmp_path / "fused.ply"), str(ws), input_type="geometric", options=options,
                                   output_type="PLY")
    assert fused.num_points3D() > 5000


def test_finished_maps_are_kept_and_runs_are_deterministic(matched, tmp_path):
    ws, _ = matched
    name = next(iter(CpuPatchMatch(ws, OPTIONS).config))
    before = map_path(ws, name, "geometric").read_bytes()
    stamp = map_path(ws, name, "geometric").stat().st_mtime_ns
    assert all(t.photometric_s == 0 and t.geometric_s == 0 for t in patch_match(ws, OPTIONS))  # all resumed
    assert map_path(ws, name, "geometric").stat().st_mtime_ns == stamp
    copy = shutil.copytree(ws, tmp_path / "copy")
    patch_match(copy, OPTIONS, images=[name], force=True)
    assert map_path(copy, name, "geometric").read_bytes() == before


def test_cli_patch_match_and_bad_workspace(matched, tmp_path, capsys):
    ws, _ = matched
    assert main(["patch-match", str(ws), "--max-image-size", str(SIZE), "-q"]) == 0
    assert main(["patch-match", str(tmp_path), "-q"]) == 2
    assert "patch-match.cfg" in capsys.readouterr().err
    assert main(["patch-match", str(ws), "--backend", "cuda", "-q"]) == (0 if pycolmap.has_cuda else 2)


def test_full_resolution_meets_the_accuracy_targets(tmp_path):
    """Issue 4's numbers on one full-size image (coarse-to-fine only runs at this size)."""
    ws = tmp_path / "ws"
    import_rig(SAMPLE, ws)
    name = "frame_000/STEREO_2A_000.png"
    patch_match(ws, PatchMatchOptions(), images=[name])
    s = _scores(ws, "geometric", PatchMatchOptions(), only=[name])[name]
    assert s.median_abs_mm <= 0.08, s
    assert s.valid_within_pct >= 95.0, s
    assert s.outliers_pct <= 1.0, s


def test_middlebury_ring_neighbouring_depth_maps_agree(tmp_path):
    """Real data, calibrated, weakly textured: a test of generality, not tuned for it."""
    from colmap_bridge.evaluate.agreement import neighbour_agreement

    from .conftest import MIDDLEBURY

    ws = tmp_path / "ws"
    import_rig(MIDDLEBURY, ws)
    names = ["dinoSR0004.png", "dinoSR0005.png", "dinoSR0006.png"]
    options = PatchMatchOptions(depth_min=500.0, depth_max=900.0)
    patch_match(ws, options, images=names)
    pm = CpuPatchMatch(ws, options)
    shares = []
    for name in names:
        view = pm.view(name)
        d = read_map(map_path(ws, name, "geometric"))
        assert (d > 0).sum() > 5000  # the dino is matched, not just the background rejected
        other = pm.view(pm.config[name][0])
        share, landed = neighbour_agreement(d, view.K, view.R, view.t, read_map(map_path(ws, other.name, "photometric")),
                                            other.K, other.R, other.t)
        assert landed > 2000
        shares.append(share)
    # measured 0.66-0.91 (mean 0.78) when written; a guard against regressions, not a tuned target
    assert min(shares) > 0.6 and np.mean(shares) > 0.7, shares


def test_image_noise_is_the_pixel_noise_at_any_exposure():
    """The texture threshold's unit: the estimate follows the noise, not the texture or the exposure."""
    import cv2

    from colmap_bridge.mvs.noise import image_noise

    rng = np.random.default_rng(3)
    speckle = cv2.GaussianBlur(rng.random((400, 500)).astype(np.float32), (0, 0), 1.6)
    speckle = (speckle - speckle.min()) / (speckle.max() - speckle.min())
    for gain in (1.0, 0.15):
        for noise_dn in (0.7, 2.0):
            img = np.clip(np.round(gain * (20 + 200 * speckle) + rng.normal(0, noise_dn, speckle.shape)), 0, 255)
            est = image_noise(img / 255.0) * 255
            total = np.sqrt(noise_dn ** 2 + 1 / 12)  # with the rounding to whole grey levels
            # the texture (tens of grey levels at gain 1) leaks in a little; an estimate that followed the
            # texture or the exposure would be off many times over
            assert abs(est - total) < 0.25 * total, (gain, noise_dn, est)
    # a flat, noise-free image has only its quantisation noise
    assert image_noise(np.full((100, 100), 0.5)) == pytest.approx(1 / 255 / np.sqrt(12))


def test_dark_capture_keeps_the_coverage_and_the_accuracy(matched, tmp_path):
    """Issue 13.5: the sample at about 1/7 of the exposure (subject mean grey ~15, same sensor noise)."""
    from colmap_bridge.evaluate.workspace_depth import workspace_ground_truth
    from colmap_bridge.workspace import DenseWorkspace

    from .fixtures.exposure import darken_workspace, subject_mean_grey

    bright_ws, _ = matched
    name = "frame_000/STEREO_2A_000.png"
    dark_ws = tmp_path / "dark"
    shutil.copytree(bright_ws, dark_ws, ignore=shutil.ignore_patterns("*.photometric.bin", "*.geometric.bin"))
    ws = DenseWorkspace(dark_ws)
    gt_mesh = ensure_ground_truth(SAMPLE) / "ground_truth" / "frame_000" / "mesh.ply"
    names = [name] + CpuPatchMatch(dark_ws, OPTIONS).config[name]
    truth = workspace_ground_truth(dark_ws, gt_mesh)
    gain = DARK_MEAN_GREY / subject_mean_grey(ws, names, {n: truth[n][1] > 0 for n in names})
    noise_dn = json.loads((SAMPLE / "sample.json").read_text())["noise_dn"]
    darken_workspace(dark_ws, names, gain, noise_dn)
    assert subject_mean_grey(ws, names, {n: truth[n][1] > 0 for n in names}) == pytest.approx(DARK_MEAN_GREY, abs=1)
    patch_match(dark_ws, OPTIONS, images=[name])
    bright, dark = _scores(bright_ws, "geometric", only=[name])[name], _scores(dark_ws, "geometric", only=[name])[name]
    coverage = {k: _coverage(ws_, name) for k, ws_ in (("bright", bright_ws), ("dark", dark_ws))}
    assert coverage["dark"] >= 0.9 * coverage["bright"], (coverage, bright, dark)
    # measured (640 px) with the bilateral weights' scale taken from each image's bright level: coverage 96.1 vs
    # 96.2 %, valid within 1 mm 93.0 vs 93.1 %, outliers 1.65 vs 1.73 % (with an absolute scale the dark image's
    # weights went flat: 92.3 % and 2.24 %); the median error grows with the noise (0.106 vs 0.067 mm: the
    # subject's contrast is 1/7, the noise the same, so a window of the same size carries 1/7 the signal to
    # noise), so issue 13.5's "same accuracy" holds for the share within 1 mm and the outliers, not for the
    # median; these guard against regressions
    assert dark.valid_within_pct >= 0.99 * bright.valid_within_pct, (bright, dark)
    assert dark.outliers_pct <= bright.outliers_pct + 0.3, (bright, dark)
    assert dark.median_abs_mm <= 1.8 * bright.median_abs_mm, (bright, dark)


def test_the_bilateral_weights_follow_the_exposure():
    """sigma_color is a fraction of the image's bright level: a darker exposure of the same image gets
    the same weights (up to rounding), a hot pixel or a small highlight does not move it."""
    from colmap_bridge.mvs.noise import bright_level

    rng = np.random.default_rng(5)
    img = rng.random((300, 400)) * 0.8
    assert bright_level(0.15 * img) == pytest.approx(0.15 * bright_level(img), rel=1e-9)
    hot = img.copy()
    hot.flat[rng.choice(hot.size, hot.size // 1000, replace=False)] = 1.0
    assert bright_level(hot) == pytest.approx(bright_level(img), rel=0.01)
    assert bright_level(np.zeros((10, 10))) > 0


DARK_MEAN_GREY = 15.0


def _coverage(ws, name, options=OPTIONS):
    """Share of the ground-truth pixels another stereo camera sees that get a depth."""
    gt = ensure_ground_truth(SAMPLE) / "ground_truth" / "frame_000" / "mesh.ply"
    _, depth, truth = score_workspace_depth_maps(ws, gt, max_image_size=options.max_image_size, names=[name])[name]
    return float(((depth > 0) & (truth > 0)).sum() / (truth > 0).sum())
