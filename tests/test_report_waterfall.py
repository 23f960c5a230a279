"""The report's loss waterfall: completeness after each stage against the truth, and without truth the
share of each image's foreground the matchers match and the mesh covers."""
import numpy as np
import pytest

from colmap_bridge.evaluate.distance import sample_surface
from colmap_bridge.report.waterfall import foreground, foreground_shares, map_points, truth_waterfall
from colmap_bridge.workspace import View
from samples.generator.subjects import sphere_grid


@pytest.fixture(scope="module")
def sphere():
    d, f = sphere_grid(60, 120)
    v = d * 25.0
    views = np.where(v[f].mean(axis=1)[:, 0] > 0, 2, 4).astype(np.uint8)  # one side "one pair", the other both
    views[v[f].mean(axis=1)[:, 2] < -20] = 1  # the back: one camera, not scored
    return v, f, views


def _points_where(v, f, keep):
    pts, tri = sample_surface(v, f, 0.2, seed=5)
    return pts[keep(pts)]


def test_truth_waterfall_measures_what_each_stage_loses(sphere):
    v, f, views = sphere
    stages = {
        "matcher a": _points_where(v, f, lambda p: p[:, 1] > 0),  # the top half
        "matcher b": _points_where(v, f, lambda p: p[:, 1] <= 0),
        "matchers": None,  # the union of the two
        "fusion": _points_where(v, f, lambda p: ~((p[:, 0] > 0) & (p[:, 1] > 12))),  # loses a cap on the x > 0 side
        "cleanup": _points_where(v, f, lambda p: ~((p[:, 0] > 0) & (p[:, 1] > 12)) & (p[:, 1] > -22)),
        "mesh": _points_where(v, f, lambda p: p[:, 1] > -22),  # fills the cap back in
    }
    w = truth_waterfall(stages, v, f, stereo_views=views, tolerance_mm=0.5, sample_spacing_mm=0.5)
    scored = views >= 2
    samples, tri = sample_surface(v, f[scored], 0.5, seed=0)
    cap = (samples[:, 0] > 0) & (samples[:, 1] > 12)
    bottom = samples[:, 1] <= -22
    c = w["completeness_pct"]
    assert c["matchers"] > 99.5 and c["matcher a"] == pytest.approx(50, abs=3) and c["matcher b"] == pytest.approx(50, abs=3)
    assert c["fusion"] == pytest.approx(100 * (1 - cap.mean()), abs=1.5)
    assert w["stages"]["fusion"]["lost_pct"] == pytest.approx(100 * cap.mean(), abs=1.5)
    assert w["stages"]["cleanup"]["lost_pct"] == pytest.approx(100 * (bottom & ~cap).mean(), abs=1.5)
    assert w["stages"]["mesh"]["gained_pct"] == pytest.approx(100 * cap.mean(), abs=1.5)
    # the cap lies on the side seen by two stereo cameras only
    lost = w["stages"]["fusion"]["lost_by_group_pct"]
    assert lost["seen_by_2_stereo_cameras"] > 10 and lost["seen_by_4_stereo_cameras"] < 0.5
    assert "seen_by_1_stereo_cameras" not in w["stages"]["fusion"]  # not scored
    assert "lost_pct" not in w["stages"]["matcher a"] and "lost_pct" not in w["stages"]["matchers"]


def test_points_off_the_surface_do_not_count(sphere):
    v, f, views = sphere
    pts, _ = sample_surface(v, f, 0.3, seed=5)
    w = truth_waterfall({"matchers": pts * 1.08, "mesh": pts}, v, f, stereo_views=views, tolerance_mm=1.0)
    assert w["completeness_pct"]["matchers"] < 1 and w["completeness_pct"]["mesh"] > 99.5  # 2 mm off
    assert w["stages"]["mesh"]["lost_pct"] == 0 and w["stages"]["mesh"]["gained_pct"] > 99


def test_map_points_back_projects_a_dense_depth_map():
    K = np.array([[500.0, 0, 320.5], [0, 500.0, 240.5], [0, 0, 1]])
    a = np.radians(20)
    R = np.array([[np.cos(a), 0, -np.sin(a)], [0, 1, 0], [np.sin(a), 0, np.cos(a)]])
    view = View(name="x", K=K, R=R, t=np.array([5.0, -3.0, 800.0]), width=640, height=480)
    rng = np.random.default_rng(0)
    world = rng.normal(0, 30, (50, 3))
    uv, z = view.project(world)
    cols, rows = np.round(uv).astype(int).T
    depth = np.zeros((480, 640))
    depth[rows, cols] = z
    back = map_points(view, depth)
    cam = np.stack([cols, rows, np.ones_like(cols)], 1) @ np.linalg.inv(K).T * z[:, None]  # the integer-pixel rays
    expected = (cam - view.t) @ R
    order = np.lexsort((cols, rows))
    assert np.allclose(np.sort(back, axis=0), np.sort(expected[order], axis=0))


def test_foreground_shares_of_an_image():
    grey = np.zeros((100, 120), np.uint8)
    grey[20:80, 30:90] = 120 + (np.indices((60, 60)).sum(axis=0) % 7) * 10  # the lit subject
    grey[45:55, 55:65] = 12  # a dark spot inside it (deep shadow) still belongs to the subject
    grey = np.clip(grey.astype(int) + np.random.default_rng(0).integers(0, 2, grey.shape), 0, 255).astype(np.uint8)
    fg = foreground(grey)
    assert fg[20:80, 30:90].all() and fg.sum() == 3600
    matched_a = np.zeros_like(fg)
    matched_a[20:50, 30:90] = True
    matched_b = np.zeros_like(fg)
    matched_b[40:80, 30:90] = True
    matched_b[0:10, 0:10] = True  # outside the subject: not a share of the foreground
    meshed = np.zeros_like(fg)
    meshed[20:65, 30:90] = True
    s = foreground_shares(fg, {"a": matched_a, "b": matched_b}, meshed)
    assert s["foreground_pct_of_image"] == pytest.approx(100 * 3600 / 12000)
    assert s["a_pct_of_foreground"] == pytest.approx(50) and s["b_pct_of_foreground"] == pytest.approx(100 * 40 / 60)
    assert s["matched_pct_of_foreground"] == pytest.approx(100)
    assert s["meshed_pct_of_foreground"] == pytest.approx(75) and s["meshed_and_matched_pct_of_foreground"] == pytest.approx(75)
