"""Seed-and-grow on a real two-camera pair (Middlebury cones, tests/data, at half size): accuracy
against its ground-truth disparity, and the same depths whatever way the pair is oriented
(the rig turned about the optical axes: a vertical and two oblique pairs, one upside down)."""
from __future__ import annotations

import numpy as np
import pytest

from colmap_bridge.mvs.seedgrow import SeedGrowOptions
from tests.fixtures.stereo_pair import (back_to_original, check_scores, load_cones, nonoccluded, pair_views, score,
                                        seedgrow_disparity, turned_view)

SCALE = 0.5


@pytest.fixture(scope="module")
def cones():
    left, right, gt = load_cones(SCALE)
    ref, tgt = pair_views(left, right)
    d_range = (1.0, float(np.ceil(gt.max() * 1.15)))  # the truth's range and a margin, as SGBM is given
    return ref, tgt, gt, nonoccluded(gt), d_range


@pytest.fixture(scope="module")
def horizontal(cones):
    ref, tgt, gt, nocc, d_range = cones
    return seedgrow_disparity(ref, tgt, d_range)


def test_cones_density_and_bad2_against_ground_truth(cones, horizontal):
    """Measured at half size (defaults, with the patches' support weights and the competition at
    depth edges): 0.925 of the non-occluded pixels, 1.2 % more than 2 px off (without the
    competition 0.930 at 1.8 %; plain patches: 0.910 at 1.8 %; SGBM 5x5: 0.91 at 2.3-2.7 %). The
    bounds sit a little below (0.920, 1.4 %), to catch a regression: the density bound was 0.925
    before the competition, which trades 0.005 of density at half size (none at full size) for
    a third fewer wrong pixels; the bad-2 bound was 2.0 %."""
    ref, tgt, gt, nocc, d_range = cones
    disparity, state = horizontal
    density, bad = score(disparity, gt, nocc)
    assert density >= 0.920 and bad <= 0.014, (density, bad, state.stats)
    # the checks in the matcher remove what they are for: the left-right check acts, and turning
    # it off leaves more wrong pixels
    assert state.stats["left_right_removed"] > 0
    plain, _ = seedgrow_disparity(ref, tgt, d_range, SeedGrowOptions(left_right_max_diff=0))
    assert score(plain, gt, nocc)[1] > bad


def test_each_post_check_removes_mostly_what_the_growth_got_wrong(cones, horizontal):
    """Each of the skew, left-right and median checks removes pixels, and what it removes is off
    by > 2 px far more often than the grown map's pixels are. Measured at half size over the
    non-occluded pixels (with the competition at depth edges): grown 0.980 density, 2.3 % wrong;
    skew removes 1123 px (20 % wrong), left-right 600 (22 %), median 241 (22 %): each about 9
    times the grown map's rate (4 asserted; before the competition: 2.9 % grown, 22-24 % removed).
    The grown map also bounds what any check can reach: its density before checks."""
    ref, tgt, gt, nocc, d_range = cones
    _, state = horizontal
    scores = check_scores(ref, state, gt, nocc)
    grown, wrong = scores["grown"]
    base = wrong / grown
    for name in ("skew", "left-right", "median"):
        n, w = scores[name]
        assert n > 0 and w / n >= 4 * base, (name, n, w, base)


def test_competition_at_depth_edges_returns_fattened_pixels_to_their_surface(cones, horizontal):
    """Growth spills the nearer surface over depth edges by up to a patch radius, in both
    matching directions alike (the left-right check cannot see it). The competition at the
    edges gives those pixels back to the surface across the edge: the grown map, before any
    check, has fewer wrong pixels at the same density, and so has the final one. Measured at
    half size: grown 2.9 % -> 2.3 % wrong, final 1.8 % -> 1.2 % at density 0.930 -> 0.925."""
    ref, tgt, gt, nocc, d_range = cones
    _, state = horizontal
    off, off_state = seedgrow_disparity(ref, tgt, d_range, SeedGrowOptions(edge_window=0))
    assert state.stats["edge_changed"] > 0 and state.stats["reverse_edge_changed"] > 0
    grown, wrong = check_scores(ref, state, gt, nocc)["grown"]
    grown_off, wrong_off = check_scores(ref, off_state, gt, nocc)["grown"]
    assert abs(grown - grown_off) <= 0.001 * nocc.sum() and wrong <= 0.85 * wrong_off, \
        (grown, wrong, grown_off, wrong_off)
    density, bad = score(horizontal[0], gt, nocc)
    off_density, off_bad = score(off, gt, nocc)
    assert bad <= 0.8 * off_bad and density >= off_density - 0.01, (density, bad, off_density, off_bad)


def test_support_weights_match_more_of_the_pixels_by_depth_edges(cones, horizontal):
    """Without support weights a patch across a depth edge is dominated by the other surface's
    samples and its pixel is lost (or matched wrong): the weights match more pixels at no more
    wrong ones (measured: +0.020 density, bad-2 the same)."""
    ref, tgt, gt, nocc, d_range = cones
    density, bad = score(horizontal[0], gt, nocc)
    plain, _ = seedgrow_disparity(ref, tgt, d_range, SeedGrowOptions(support_contrast=0))
    p_density, p_bad = score(plain, gt, nocc)
    assert density >= p_density + 0.007 and bad <= p_bad + 0.002, (density, bad, p_density, p_bad)


def _turned_disparity(ref, tgt, d_range, shape, *degrees):
    """Seed-and-grow on the rig with both cameras turned by each of ``degrees`` in turn, read back
    at the original left pixels."""
    H = np.eye(3)
    box = ref  # the seed volume stays the unturned left frustum (the world does not turn)
    for angle in degrees:
        ref, H_step = turned_view(ref, angle)
        tgt, _ = turned_view(tgt, angle)
        H = H_step @ H
    disparity, _ = seedgrow_disparity(ref, tgt, d_range, box_view=box)
    return back_to_original(disparity, H, shape)


@pytest.mark.parametrize("degrees", [90.0, 180.0, 30.0, -135.0])
def test_any_orientation_gives_the_same_depths(cones, horizontal, degrees):
    """Turned by a multiple of 90 degrees the images are the same pixels: the depths must come out
    the same as the horizontal pair's. Turned obliquely, the images are resampled (here, then by
    the rectification), which smooths the fine texture and by itself costs accuracy (measured:
    bad-2 1.8 % -> 2.3-2.5 %); the oblique pair is held to a horizontal one whose images went
    through the same two resamplings (turned by the angle and back)."""
    ref, tgt, gt, nocc, d_range = cones
    disparity = _turned_disparity(ref, tgt, d_range, gt.shape, degrees)
    exact = degrees % 90 == 0
    base = horizontal[0] if exact else _turned_disparity(ref, tgt, d_range, gt.shape, degrees, -degrees)
    density, bad = score(disparity, gt, nocc)
    base_density, base_bad = score(base, gt, nocc)
    both = nocc & np.isfinite(disparity) & np.isfinite(base)
    diff = np.abs(disparity - base)[both]
    figures = (degrees, density, bad, base_density, base_bad, np.median(diff), np.mean(diff > 1.0))
    # measured: within 0.001 / 0.0005 (exact), 0.006 / 0.003 (oblique)
    assert abs(density - base_density) <= (0.005 if exact else 0.015), figures
    assert bad <= base_bad + (0.001 if exact else 0.005), figures
    assert both.sum() >= (0.98 if exact else 0.93) * min(density, base_density) * nocc.sum(), figures
    assert np.median(diff) <= (0.01 if exact else 0.05), figures
    assert np.mean(diff > 1.0) <= (0.001 if exact else 0.01), figures


def test_defaults_seed_from_the_depth_range_alone(cones, horizontal):
    """No seed volume (the default): seeds on the pixel lattice over the depth range the workspace
    gives each image. The pair lies metres from the world origin, far outside any fixed box; it
    must match as well as with a box fitted to its frustum."""
    from colmap_bridge.mvs.seedgrow import match_pair
    from tests.fixtures.stereo_pair import BASELINE, FOCAL, disparity_on

    ref, tgt, gt, nocc, d_range = cones
    near, far = FOCAL * BASELINE / d_range[1], FOCAL * BASELINE / d_range[0]
    state = match_pair(ref, tgt, depth_range=(near, far))
    density, bad = score(disparity_on(ref, state), gt, nocc)
    boxed = score(horizontal[0], gt, nocc)
    assert density >= boxed[0] - 0.01 and bad <= boxed[1] + 0.003, (density, bad, boxed)
    with pytest.raises(Exception, match="depth range"):
        match_pair(ref, tgt)  # neither a box nor a range: said, not silently empty
