"""The scores are right: known answers on known surfaces."""
import json

import numpy as np
import pytest

from colmap_bridge.cli import main
from colmap_bridge.evaluate import MeshDistance, sample_surface, score_depth, score_points
from colmap_bridge.evaluate.distance import brute_force_distance, closest_on_triangles, triangle_areas
from colmap_bridge.exr import write_exr
from colmap_bridge.meshio import write_ply


def uv_sphere(radius=20.0, n_lat=40, n_lon=80):
    lat = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    v = np.stack([np.sin(la) * np.cos(lo), np.sin(la) * np.sin(lo), np.cos(la)], -1).reshape(-1, 3)
    v = np.vstack([[0, 0, 1], v, [0, 0, -1]]) * radius
    ring = lambda i, j: 1 + i * n_lon + (j % n_lon)  # noqa: E731
    faces = []
    for j in range(n_lon):
        faces += [[0, ring(0, j), ring(0, j + 1)], [len(v) - 1, ring(n_lat - 2, j + 1), ring(n_lat - 2, j)]]
        for i in range(n_lat - 2):
            faces += [[ring(i, j), ring(i + 1, j), ring(i + 1, j + 1)], [ring(i, j), ring(i + 1, j + 1), ring(i, j + 1)]]
    return v, np.array(faces)


def facet_normals(v, f):
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def test_closest_point_on_triangle_matches_brute_force():
    rng = np.random.default_rng(0)
    a, b, c = rng.normal(size=(3, 1, 3))
    p = rng.normal(0, 2, (300, 3))
    q = closest_on_triangles(p, *(np.repeat(x, len(p), 0) for x in (a, b, c)))
    u, w = np.meshgrid(np.linspace(0, 1, 300), np.linspace(0, 1, 300))
    keep = u + w <= 1
    dense = a + u[keep][:, None] * (b - a) + w[keep][:, None] * (c - a)
    brute = np.min(np.linalg.norm(p[:, None] - dense[None], axis=2), axis=1)
    exact = np.linalg.norm(p - q, axis=1)
    assert np.all(exact <= brute + 1e-12)  # never farther than any point of the triangle
    np.testing.assert_allclose(exact, brute, atol=1e-2)  # and as close as the grid resolves


def test_mesh_distance_is_exact_against_all_triangles():
    v, f = uv_sphere()
    rng = np.random.default_rng(1)
    q = rng.normal(size=(400, 3)) * 12
    d = MeshDistance(v, f).query(q)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    brute = np.array([np.linalg.norm(x - closest_on_triangles(np.repeat(x[None], len(f), 0), a, b, c), axis=1).min()
                      for x in q])
    np.testing.assert_allclose(d, brute, atol=1e-12)


def random_soup(rng, n_vertices=200, n_faces=400):
    """Triangles between random vertices (long, crossing, overlapping), some collapsed to an edge or a point."""
    v = rng.normal(size=(n_vertices, 3)) * rng.uniform(0.5, 20, 3)
    f = rng.integers(0, n_vertices, (n_faces, 3))
    f[:15, 1] = f[:15, 0]  # two corners the same
    f[15:25] = f[15:25, :1]  # all three the same: a point
    mid = 0.5 * (v[f[25:40, 0]] + v[f[25:40, 1]])  # three distinct but collinear corners
    f[25:40, 2] = np.arange(len(v), len(v) + 15)
    return np.vstack([v, mid]), f


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mesh_distance_equals_brute_force_on_random_meshes(seed):
    rng = np.random.default_rng(seed)
    v, f = random_soup(rng)
    on, tri = sample_surface(v, f[40:], 2.0, seed=seed)
    q = np.vstack([rng.normal(size=(300, 3)) * 25,  # around and inside
                   rng.normal(size=(30, 3)) * 1e4,  # far away: every box is about as near
                   on[:200], v[f[:40]].reshape(-1, 3)])  # on the surface, on the degenerate triangles
    d, nearest = MeshDistance(v, f).query(q, return_faces=True)
    brute = brute_force_distance(q, v, f)
    np.testing.assert_allclose(d, brute, rtol=1e-12, atol=1e-9)
    assert np.all(d[330:] < 1e-6)
    # the face it names is at that distance
    own = np.array([brute_force_distance(q[i:i + 1], v, f[nearest[i]:nearest[i] + 1])[0] for i in range(0, len(q), 7)])
    np.testing.assert_allclose(own, d[::7], rtol=1e-12, atol=1e-9)


def test_mesh_distance_of_a_single_sliver_and_no_points():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])  # zero area: its distance is the segment's
    md = MeshDistance(v, [[0, 1, 2]])
    np.testing.assert_allclose(md.query([[1, 3, 4], [-3, 0, 4], [2.5, 0, 0]]), [5, 5, 0.5])
    assert md.query(np.zeros((0, 3))).shape == (0,)
    with pytest.raises(ValueError):
        MeshDistance(v, np.zeros((0, 3), int))

def test_ground_truth_against_itself_is_perfect():
    v, f = uv_sphere()
    pts, _ = sample_surface(v, f, 0.2, seed=0)
    s = score_points(pts, v, f, tolerance_mm=1.0, sample_spacing_mm=0.2, seed=0)
    assert s.accuracy_mm < 1e-9 and s.completeness_mm < 1e-9
    assert s.precision_pct == 100 and s.recall_pct == 100 and s.f1_pct == 100 and s.completeness_pct == 100


def test_surface_offset_along_normals_scores_its_offset():
    v, f = uv_sphere()
    pts, tri = sample_surface(v, f, 0.3, seed=0)
    moved = pts + 0.1 * facet_normals(v, f)[tri]
    s = score_points(moved, v, f, tolerance_mm=0.05, sample_spacing_mm=0.3, seed=0)
    assert s.accuracy_mm == pytest.approx(0.1, abs=1e-3)
    assert s.completeness_mm == pytest.approx(0.1, abs=1e-3)
    assert s.precision_pct == 0 and s.recall_pct == 0
    s2 = score_points(moved, v, f, tolerance_mm=0.15, sample_spacing_mm=0.3, seed=0)
    assert s2.precision_pct == 100 and s2.recall_pct == 100


def test_cut_away_region_loses_its_share_of_completeness():
    v, f = uv_sphere(radius=10.0)
    cut = v[f].mean(axis=1)[:, 2] > 5
    areas = triangle_areas(v, f)
    share = 100 * areas[cut].sum() / areas.sum()
    tol = 0.2
    pts, _ = sample_surface(v, f[~cut], 0.08, seed=2)
    s = score_points(pts, v, f, tolerance_mm=tol, sample_spacing_mm=0.1, seed=3)
    band = 100 * 2 * np.pi * np.sqrt(10**2 - 5**2) * tol / areas.sum()  # cut points within tol still count
    loss = 100 - s.recall_pct
    assert share - band - 0.2 <= loss <= share + 0.2
    assert s.precision_pct == 100
    seen = score_points(pts, v, f, tolerance_mm=tol, sample_spacing_mm=0.1, seed=3, gt_visible_faces=~cut)
    assert seen.recall_pct == 100  # ground truth no camera saw does not count


def test_depth_scores():
    rng = np.random.default_rng(4)
    gt = rng.uniform(700, 900, (100, 120))
    gt[:10] = 0
    s = score_depth(gt, gt)
    assert s.median_abs_mm == 0 and s.valid_within_pct == 100 and s.outliers_pct == 0 and s.gt_pixels == 90 * 120
    assert score_depth(gt + 0.05, gt).median_abs_mm == pytest.approx(0.05)
    holes = gt + 0.05
    holes[50:80] = 0
    assert score_depth(holes, gt).valid_within_pct == pytest.approx(100 * 60 / 90)
    wild = gt + 0.05
    wild[20:29] += 5.0
    assert score_depth(wild, gt).outliers_pct == pytest.approx(10.0)
    assert score_depth(wild, gt, mask=np.arange(100)[:, None] >= 29).outliers_pct == 0


def test_evaluate_command_writes_json_table_and_heatmap(tmp_path, capsys):
    import cv2

    v, f = uv_sphere()
    write_ply(tmp_path / "gt.ply", v, f, face_props={"stereo_views": np.full(len(f), 2, np.uint8)})
    pts, tri = sample_surface(v, f, 0.5, seed=0)
    write_ply(tmp_path / "cloud.ply", pts + 0.1 * facet_normals(v, f)[tri])
    assert main(["evaluate", str(tmp_path / "cloud.ply"), "--gt", str(tmp_path / "gt.ply"), "--tolerance", "0.15",
                 "--json", str(tmp_path / "s.json"), "--heatmap", str(tmp_path / "h.png")]) == 0
    out = capsys.readouterr().out
    assert "accuracy" in out and "F1" in out
    doc = json.loads((tmp_path / "s.json").read_text())
    assert doc["kind"] == "surface" and doc["accuracy_mm"] == pytest.approx(0.1, abs=2e-3)
    assert doc["precision_pct"] == 100 and doc["tolerance_mm"] == 0.15
    assert cv2.imread(str(tmp_path / "h.png")) is not None

    gt = np.full((50, 60), 800.0)
    write_exr(tmp_path / "gt.exr", gt)
    write_exr(tmp_path / "d.exr", gt + 0.3)
    assert main(["evaluate", str(tmp_path / "d.exr"), "--gt-depth", str(tmp_path / "gt.exr"),
                 "--json", str(tmp_path / "d.json"), "--heatmap", str(tmp_path / "dh.png")]) == 0
    assert json.loads((tmp_path / "d.json").read_text())["median_abs_mm"] == pytest.approx(0.3, abs=1e-4)


def test_evaluate_bad_input_exits_2(tmp_path, capsys):
    v, f = uv_sphere()
    write_ply(tmp_path / "gt.ply", v, f)  # no stereo_views property
    write_ply(tmp_path / "cloud.ply", v)
    assert main(["evaluate", str(tmp_path / "cloud.ply"), "--gt", str(tmp_path / "gt.ply")]) == 2
    err = capsys.readouterr().err
    assert "gt.ply" in err and "'stereo_views'" in err
    assert main(["evaluate", str(tmp_path / "missing.ply"), "--gt", str(tmp_path / "gt.ply"), "--all-ground-truth"]) == 2
    assert "missing.ply" in capsys.readouterr().err
    (tmp_path / "bad.ply").write_text("not a ply")
    assert main(["evaluate", str(tmp_path / "bad.ply"), "--gt", str(tmp_path / "gt.ply"), "--all-ground-truth"]) == 2
    assert "not a PLY file" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.json"))
