"""Cleanup of bad topology: duplicated vertices, degenerate and duplicate faces, non-manifold
edges and vertices, tiny islands; and hole filling that copes with what is left."""
import numpy as np
import pytest

from blender_addon.geometry import (CleanupOptions, clean_mesh, fill_holes, find_boundary_loops, punch_holes, shapes, smooth,
                                    topology)


def edge_face_counts(faces, n):
    _, counts = topology.edge_face_counts(faces, n)
    return counts


def vertex_fan_count(faces, n):
    """Number of separate face fans per vertex."""
    fans = topology.corner_fans(faces, n)
    pairs = np.unique(np.stack([faces.ravel(), fans], axis=1), axis=0)
    return np.bincount(pairs[:, 0], minlength=n)


def test_triangle_soup_is_welded_back_into_a_closed_sphere():
    v, f = shapes.icosphere(3, 20.0)
    soup_v = v[f].reshape(-1, 3)
    soup_f = np.arange(len(soup_v)).reshape(-1, 3)
    out_v, out_f, report = clean_mesh(soup_v, soup_f)
    assert len(out_v) == len(v) and len(out_f) == len(f)
    assert report.merged_vertices == len(soup_v) - len(v)
    assert find_boundary_loops(out_f, len(out_v)) == []
    assert "merged vertices: %d" % report.merged_vertices in report.summary()


def test_degenerate_and_duplicate_faces_are_removed_and_counted():
    v, f = shapes.grid(6, 6)
    v = np.vstack([v, [[0.5, 0.0, 0.0]]])  # on the edge (0, 1): a zero-area sliver with it
    bad = np.array([[0, 0, 7], [3, 9, 3], [0, 36, 1], [14, 15, 21], [21, 15, 14]])
    out_v, out_f, report = clean_mesh(v, np.vstack([f, bad]), CleanupOptions(min_island_faces=0))
    assert report.repeated_vertex_faces == 2 and report.zero_area_faces == 1 and report.duplicate_faces == 2
    assert len(out_f) == len(f)
    assert report.unused_vertices_removed == 1 and len(out_v) == 36


def test_non_manifold_fan_is_split_into_manifold_sheets():
    """Three sheets sharing one edge (a book with three pages)."""
    v = np.array([[0, 0, 0], [0, 1, 0], [1, 0.5, 0], [-1, 0.5, 0], [0, 0.5, 1.0]], float)
    f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    out_v, out_f, report = clean_mesh(v, f, CleanupOptions(min_island_faces=0, min_island_area_fraction=0))
    assert report.non_manifold_edges == 1 and report.vertex_copies_added == 2
    assert np.all(edge_face_counts(out_f, len(out_v)) <= 2)
    # the flat, consistently oriented pair stays joined
    joined = np.nonzero(edge_face_counts(out_f, len(out_v)) == 2)[0] // 3
    assert set(joined) == {0, 1}


def test_bow_tie_vertex_gets_one_copy_per_fan():
    v = np.array([[0, 0, 0], [1, 1, 0], [-1, 1, 0], [1, -1, 0], [-1, -1, 0]], float)
    f = np.array([[0, 1, 2], [0, 4, 3]])
    out_v, out_f, report = clean_mesh(v, f, CleanupOptions(min_island_faces=0, min_island_area_fraction=0))
    assert report.non_manifold_vertices == 1 and report.vertex_copies_added == 1 and len(out_v) == 6
    assert np.all(vertex_fan_count(out_f, len(out_v)) == 1)


def test_small_islands_go_and_the_main_piece_stays():
    v, f = shapes.icosphere(3, 20.0)
    crumb_v, crumb_f = shapes.icosphere(0, 0.5)  # 20 faces, 0.06 % of the area
    v2 = np.vstack([v, crumb_v + 100.0])
    f2 = np.vstack([f, crumb_f + len(v)])
    out_v, out_f, report = clean_mesh(v2, f2)
    assert report.islands_removed == 1 and report.island_faces_removed == len(crumb_f)
    assert len(out_f) == len(f) and np.allclose(out_v, v)
    with pytest.raises(ValueError, match="min_island_area_fraction"):
        CleanupOptions(min_island_area_fraction=2)


def bad_scan():
    """A punched plane with the defects of a real scan: duplicated vertices, a fin of three
    faces on one edge, a bow-tie flap, zero-area and repeated faces, a floating crumb."""
    v, f = shapes.grid(30, 30)
    f = punch_holes(v, f, [[10.0, 10.0, 0], [20.0, 18.0, 0]], [5.0, 7.0])
    n = len(v)
    extra_v = np.vstack([
        v[[100, 101]],  # duplicates of two vertices
        [[100.0, 100.0, 100.0], [101.0, 100.0, 100.0], [100.0, 101.0, 100.0]],  # crumb
        [[3.5, 3.5, 2.0]],  # fin apex on edge (3*30+3, 3*30+4)
        [[-1.0, -1.0, 0.0], [-1.0, -0.5, 0.0]],  # flap touching corner vertex 0 only
    ])
    e = n + np.arange(len(extra_v))
    extra_f = np.array([
        [e[0], e[1], 131],  # the grid face (100, 101, 131) again, on duplicated vertices
        [e[2], e[3], e[4]],
        [93, 94, e[5]],  # fin: third face on an interior edge
        [0, e[6], e[7]],  # bow-tie at vertex 0
        [200, 201, 201],  # repeated vertex
        [300, 301, 302],  # zero area (collinear)
        f[5],  # duplicate
    ])
    return np.vstack([v, extra_v]), np.vstack([f, extra_f])


def test_a_bad_scan_is_repaired_then_filled_and_the_report_says_what_was_done():
    v, f = bad_scan()
    out_v, out_f, report = clean_mesh(v, f)
    assert report.merged_vertices == 2
    assert report.repeated_vertex_faces == 1 and report.zero_area_faces == 1
    assert report.duplicate_faces == 2  # f[5] and the face rebuilt from duplicated vertices
    assert report.non_manifold_edges == 1 and report.non_manifold_vertices >= 1
    assert report.islands_removed >= 2  # crumb and the split-off fin (the flap too, unless it stayed on)
    assert np.all(edge_face_counts(out_f, len(out_v)) <= 2)
    assert np.all(vertex_fan_count(out_f, len(out_v))[np.unique(out_f)] == 1)
    filled_v, filled_f, holes = fill_holes(out_v, out_f)
    assert len(holes.filled) == 2 and len(find_boundary_loops(filled_f, len(filled_v))) == 1
    summary = report.summary()
    for words in ("merged vertices", "zero area faces", "non manifold edges", "islands removed"):
        assert words in summary


def test_hole_filling_does_not_crash_on_bad_topology_left_as_is():
    v, f = bad_scan()
    out_v, out_f, report = fill_holes(v, f)
    assert report.loops_found >= 3 and len(report.filled) >= 2
    assert np.isfinite(out_v).all() and out_f.max() < len(out_v)


@pytest.mark.parametrize("call", [clean_mesh, fill_holes, smooth])
def test_faces_naming_missing_vertices_are_refused_with_a_clear_error(call):
    v, f = shapes.grid(4, 4)
    with pytest.raises(ValueError, match=r"indices 0\.\.16 but expected 0\.\.15"):
        call(v, np.vstack([f, [[0, 1, 16]]]))
    with pytest.raises(ValueError, match=r"expected \(m, 3\)"):
        call(v, np.zeros((2, 4), int))


def test_a_crack_left_by_a_removed_sliver_is_reported_not_filled_with_another_sliver():
    v, f = shapes.grid(6, 6)  # vertex 14 = (2, 2), 15 = (3, 2), face (8, 15, 14) below their edge
    v = np.vstack([v, [[2.5, 2.0, 0.0]]])  # 36 lies on the edge (14, 15)
    below = np.nonzero((np.sort(f, axis=1) == [8, 14, 15]).all(axis=1))[0]
    f = np.vstack([np.delete(f, below, axis=0), [[8, 15, 36], [8, 36, 14]],
                   [[14, 36, 15]]])  # the zero-area sliver closing the T-junction
    assert find_boundary_loops(f, len(v)) and len(find_boundary_loops(f, len(v))) == 1
    out_v, out_f, cleanup = clean_mesh(v, f)
    assert cleanup.zero_area_faces == 1
    _, _, holes = fill_holes(out_v, out_f)
    cracks = [h for h in holes.skipped if "no area" in h.reason]
    assert len(cracks) == 1 and cracks[0].stats.edge_count == 3 and not holes.filled
