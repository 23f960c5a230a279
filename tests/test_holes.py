"""Hole filling on the sample's ground-truth face scan with punched holes (issue 8)."""
import numpy as np
import pytest

from samples.holes import TrueSurface, fill_truth, hole_metrics, punched_face_scan
from blender_addon.geometry import HoleOptions, fill_holes, find_boundary_loops, loop_stats


@pytest.fixture(scope="session")
def filled_scan():
    v0, f0, punched, centres, diameters = punched_face_scan()
    v, f, report = fill_holes(v0, punched)
    rows = hole_metrics(v0, f0, punched, v, f, report, centres, diameters)
    return v0, f0, punched, v, f, report, rows


def test_the_fixture_is_an_open_scan_with_one_border_and_the_punched_holes(filled_scan):
    v0, f0, punched, *_ = filled_scan
    assert len(find_boundary_loops(f0, len(v0))) == 1
    assert len(find_boundary_loops(punched, len(v0))) >= 13  # 12 sites, the 2 mm one may split in two


def test_after_filling_only_the_outer_border_remains(filled_scan):
    v0, f0, punched, v, f, report, rows = filled_scan
    loops = find_boundary_loops(f, len(v))
    assert len(loops) == 1
    border = loop_stats(v, loops[0])
    original = loop_stats(v0, find_boundary_loops(f0, len(v0))[0])
    assert border.edge_count == original.edge_count
    assert border.perimeter == pytest.approx(original.perimeter)
    assert len(report.skipped) == 0 and all(r["filled"] for r in rows)


def test_filled_surface_lies_on_the_ground_truth(filled_scan):
    rows = filled_scan[-1]
    for r in rows:
        if r["diameter"] <= 10:
            assert r["mean_distance"] <= 0.2, r
        else:  # not promised by the issue, but a regression guard for the 12 and 15 mm holes
            assert r["mean_distance"] <= 0.3, r
    # most holes are on smooth skin and come out far closer than the promise (0.005 mm measured)
    assert np.median([r["mean_distance"] for r in rows]) <= 0.02


def test_new_triangles_are_well_shaped(filled_scan):
    rows = filled_scan[-1]
    angles = np.concatenate([r["angles"] for r in rows])
    assert (angles >= 20).mean() >= 0.95
    assert angles.min() > 5


def test_new_edges_match_the_boundary_density(filled_scan):
    rows = filled_scan[-1]
    ratios = np.concatenate([r["ratios"] for r in rows])
    assert len(ratios) > 300
    assert ratios.min() >= 0.5 and ratios.max() <= 2.0


def test_new_geometry_is_appended_per_hole_and_consistently_oriented(filled_scan):
    v0, f0, punched, v, f, report, _ = filled_scan
    # the regular grid's rims need no edits, so its faces are an unchanged prefix
    assert not report.rim.edited
    assert np.array_equal(v[:len(v0)], v0) and np.array_equal(f[:len(punched)], punched)
    assert sum(h.new_faces for h in report.holes) == len(f) - len(punched)
    assert sum(h.new_vertices for h in report.holes) == len(v) - len(v0)
    # every directed edge at most once: the patches are oriented like the scan
    directed = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    assert len(np.unique(directed, axis=0)) == len(directed)


def test_size_limits_skip_holes_with_a_reason(filled_scan):
    v0, _, punched, *_ = filled_scan
    v, f, report = fill_holes(v0, punched, HoleOptions(max_diameter_mm=9.0))
    skipped = report.skipped
    assert skipped and all(h.stats.diameter > 9.0 and "wider than 9 mm" in h.reason for h in skipped)
    assert all(h.stats.diameter <= 9.0 for h in report.filled)
    assert len(find_boundary_loops(f, len(v))) == 1 + len(skipped)
    d = report.to_dict()
    assert d["skipped"] == len(skipped) and d["filled"] == len(report.filled)
    assert f"{len(skipped)} skipped" in report.summary() and "wider than 9 mm" in report.summary()
    _, _, by_edges = fill_holes(v0, punched, HoleOptions(max_edges=20))
    assert all(h.stats.edge_count > 20 for h in by_edges.skipped) and by_edges.skipped


@pytest.fixture(scope="session")
def truth_of_sites():
    _, _, _, centres, diameters = punched_face_scan()
    return TrueSurface(centres, 0.5 * float(np.max(diameters)) + 7.0)


def test_fills_follow_the_true_surface_without_sagging(filled_scan, truth_of_sites):
    """Against the generator's analytic surface (a 4x finer mesh of it): the fill neither sinks nor
    bulges on average and is about as close to the surface as the scan around it (issue 20)."""
    v0, f0, punched, v, f, report, _ = filled_scan
    _, _, _, centres, diameters = punched_face_scan()
    rows, totals = fill_truth(v, f, punched, report, centres, diameters, truth_of_sites)
    print(totals)
    assert all(h.method == "planar" for h in report.filled)
    assert abs(totals["fill_signed"]) <= 0.01, totals  # the 3D bi-Laplacian fairing sank by 0.024 mm
    assert totals["ratio"] <= 1.5, totals  # it was 2.9 x the scan's own error
    assert totals["all_ge_20"] >= 0.99 and totals["min_angle"] >= 20, totals


def test_fills_of_a_poisson_scan_follow_the_true_surface():
    """The same sites punched into a Poisson (marching-cubes) mesh of the surface, triangles as uneven
    as a reconstruction's: rim edges of 0.004-0.2 mm beside 1 mm ones and rim corners down to 1.2
    deg, which forced needles while the fill kept the rim (96.6 % of new triangles with every angle
    >= 20 deg, smallest 0.2 deg). The rim edits (geometry.rim) merge the tiny rim edges and the
    slits and split long rim edges where the faces they change stay well shaped, and trim (remove)
    the faces around rim vertices that still force needles, the scanned surface staying where it
    was or covered by the fill."""
    from colmap_bridge.evaluate.distance import MeshDistance, sample_surface
    from blender_addon.geometry.rim import SURFACE_TOLERANCE
    from samples.holes import surface_offsets

    v0, f0, punched, centres, diameters = punched_face_scan("poisson")
    v, f, report = fill_holes(v0, punched)
    rows, totals = fill_truth(v, f, punched, report, centres, diameters)
    print(totals, report.rim.to_dict()["split_vertices"], report.rim.to_dict()["merged_vertices"])
    assert len(report.filled) == len(centres) and len(find_boundary_loops(f, len(v))) == 1
    assert abs(totals["fill_signed"]) <= 0.01, totals  # was -0.029 mm
    assert totals["ratio"] <= 1.5, totals  # was 4.1
    # every face that is not an untouched input face counted (the fill's and those merges changed or
    # splits cut): 99.95 % (one of 2105 under 20 deg) and 18.8 deg measured (issue 20.5 asks 99 % and
    # 10 deg); 96.6 % and 0.2 deg without rim edits, 97.0 % and 0.5 deg with merges and splits alone
    # (98.4 % and 2.0 deg counting the fill's faces only). Trims removed the stars the merges could
    # not fix (99.6 %, 12.7 deg), the last in-plane relocation moved the needles' free vertices.
    assert totals["all_ge_20"] >= 0.998 and totals["min_angle"] >= 17, totals
    assert totals["rim_corner_min"] >= 20 and totals["forced_under_20"] == 0, totals  # 1.2 deg and 10 before
    assert len(report.rim.trimmed) >= 10
    # trims and merges leave a manifold, consistently oriented surface: each directed edge once,
    # no edge with more than two faces, the trimmed and merged-away vertices unused
    directed = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    assert len(np.unique(directed, axis=0)) == len(directed)
    from blender_addon.geometry import topology
    assert topology.edge_face_counts(f, len(v))[1].max() == 2
    assert not np.isin(report.rim.unused_vertices, f).any()
    # the scan's surface: original vertices unmoved, the edited faces within the measured change of it
    rim = report.rim
    assert rim.edited and len(rim.merged) >= 10
    assert np.array_equal(v[:len(v0)], v0)
    edited = f[:report.filled[0].first_face]
    assert rim.surface_change_mm <= SURFACE_TOLERANCE * 1.5  # the scan's edges are at most 1.5 mm
    changed = edited[np.isin(rim.face_source(), rim.changed_faces)]
    points, _ = sample_surface(v, changed, 0.02)
    # merged faces may reach over a slit or a rim corner into the hole, but not off the surface
    _, offset = surface_offsets(points, v0, punched)
    print(f"changed faces {len(changed)}: largest offset from the scan's surface {offset.max():.5f} mm")
    # 0.0038 mm measured on the fill branch, 0.0041 mm after the merges of the day (the moved corners' own
    # offsets reach 0.0020, rim.surface_change_mm): a fifth of the 0.02 mm noise the fixture's points
    # carry along their normals; the bar is a quarter of it
    assert offset.max() <= 0.25 * 0.02
    # and the input's surface is all still there: faces no edit touched exactly on the edited faces
    # (test_holes_units checks split faces exactly), the others within the fill's accuracy
    centroid = v0[punched].mean(axis=1)
    near = (np.linalg.norm(centroid[:, None] - centres[None], axis=2) < 0.5 * diameters + 3.0).any(axis=1)
    merged = np.zeros(len(punched), bool)
    merged[np.r_[rim.changed_faces, rim.removed_faces]] = True
    exact, _ = sample_surface(v0, punched[near & ~merged], 0.05)
    assert MeshDistance(v, edited).query(exact).max() < 1e-9
    moved, _ = sample_surface(v0, punched[merged], 0.02)
    assert MeshDistance(v, f).query(moved).max() <= 0.05


def test_rim_corners_bound_the_angles_a_kept_rim_allows():
    """A rim vertex whose fill corner is 15 deg forces one triangle under 20 deg; split into two
    15 deg triangles (a 30 deg corner) it forces none that a fill could not avoid."""
    from samples.holes import rim_corners

    def ray(deg):
        return [np.cos(np.radians(deg)), np.sin(np.radians(deg)), 0.0]

    v = np.array([[0.0, 0.0, 0.0], ray(0), ray(15), ray(30)])
    corner, forced = rim_corners(v, np.array([[0, 1, 2]]), n_original=1)
    assert corner == pytest.approx(15.0) and forced == 1
    corner, forced = rim_corners(v, np.array([[0, 1, 2], [0, 2, 3]]), n_original=1)
    assert corner == pytest.approx(30.0) and forced == 0
