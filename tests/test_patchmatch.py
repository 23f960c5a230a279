"""CPU PatchMatch on the sample capture (reduced size, to keep CI fast) against ground truth."""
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
