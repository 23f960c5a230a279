"""Boundary loops, triangulation, fairing and the sparse solver on shapes with known answers."""
import numpy as np
import pytest

from blender_addon.geometry import (Cancelled, HoleOptions, fill_holes, find_boundary_loops, loop_stats, punch_holes,
                                    shapes, topology)
from blender_addon.geometry.fairing import fair
from blender_addon.geometry.sparse import CooMatrix, conjugate_gradient
from blender_addon.geometry.triangulate import triangulate_holes, triangulate_loop
from samples.holes import rim_scan


def grid_with_square_hole(n=12, hole=(4, 6)):
    """A flat grid with the cells [hole[0], hole[1]) x [hole[0], hole[1]) removed."""
    v, f = shapes.grid(n, n)
    cx, cy = v[f].mean(axis=1)[:, 0], v[f].mean(axis=1)[:, 1]
    inside = (cx > hole[0]) & (cx < hole[1]) & (cy > hole[0]) & (cy < hole[1])
    return v, f[~inside]


def test_loops_are_ordered_and_measured():
    v, f = grid_with_square_hole()
    loops = find_boundary_loops(f, len(v))
    assert len(loops) == 2
    stats = sorted((loop_stats(v, l) for l in loops), key=lambda s: s.perimeter)
    hole, border = stats
    assert hole.edge_count == 8 and hole.perimeter == pytest.approx(8.0) and hole.area == pytest.approx(4.0)
    assert hole.diameter == pytest.approx(np.sqrt(8.0)) and hole.mean_edge_length == pytest.approx(1.0)
    assert border.edge_count == 44 and border.perimeter == pytest.approx(44.0)
    for loop in loops:  # consecutive loop vertices are mesh neighbours
        step = np.linalg.norm(v[np.roll(loop, -1)] - v[loop], axis=1)
        assert np.allclose(step, 1.0)


def test_hole_order_makes_patch_triangles_face_like_the_mesh():
    v, f = grid_with_square_hole()
    loop = min(find_boundary_loops(f, len(v)), key=len)
    tris = loop[triangulate_loop(v[loop])]
    normals = topology.face_normals(v, tris, unit=False)
    assert np.all(normals[:, 2] >= -1e-12) and normals[:, 2].sum() == pytest.approx(2 * 4.0)


def test_loops_touching_at_a_bow_tie_vertex_stay_apart():
    v, f = shapes.grid(8, 8)
    centroid = v[f].mean(axis=1)
    # remove two cells meeting only at the corner vertex (4, 4)
    gone = ((np.abs(centroid[:, 0] - 3.5) < 0.5) & (np.abs(centroid[:, 1] - 3.5) < 0.5)) | \
           ((np.abs(centroid[:, 0] - 4.5) < 0.5) & (np.abs(centroid[:, 1] - 4.5) < 0.5))
    loops = find_boundary_loops(f[~gone], len(v))
    holes = [l for l in loops if len(l) == 4]
    assert len(holes) == 2 and all(36 in l for l in holes)
    out_v, out_f, report = fill_holes(v, f[~gone])
    assert len(report.filled) == 2 and len(find_boundary_loops(out_f, len(out_v))) == 1


def test_triangulation_of_a_convex_polygon_covers_it_once():
    t = np.linspace(0, 2 * np.pi, 17)[:-1]
    p = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=1)
    tris = triangulate_loop(p)
    assert len(tris) == 14 and len(np.unique(np.sort(tris, axis=1), axis=0)) == 14
    area = topology.face_areas(p, tris).sum()
    assert area == pytest.approx(0.5 * 16 * np.sin(2 * np.pi / 16))
    # chords forbidden (existing mesh edges) are not used when avoidable
    forbidden = np.zeros((16, 16), bool)
    forbidden[0, 8] = forbidden[8, 0] = True
    tris = triangulate_loop(p, forbidden=forbidden)
    edges = {tuple(e) for e in topology.unique_edges(tris)}
    assert (0, 8) not in edges


def test_long_loops_are_cut_into_pieces_that_still_tile_the_hole():
    t = np.linspace(0, 2 * np.pi, 201)[:-1]
    p = np.stack([np.cos(t), 0.5 * np.sin(t), np.zeros_like(t)], axis=1)
    (tris,) = triangulate_holes([(p, None, None)], max_dp=60)
    assert len(tris) == 198
    assert topology.face_areas(p, tris).sum() == pytest.approx(np.pi * 0.5 * np.cos(np.pi / 200) ** 2, rel=1e-3)
    assert np.all(topology.face_normals(p, tris)[:, 2] > 0)


def test_a_hole_in_a_plane_is_filled_flat_with_fresh_vertices():
    v, f = shapes.grid(30, 30, spacing=1.0)
    punched = punch_holes(v, f, [[15.0, 15.0, 0.0]], [9.0])
    out_v, out_f, report = fill_holes(v, punched)
    (hole,) = report.holes
    assert hole.filled and hole.new_vertices > 10
    new_v = out_v[hole.first_vertex:hole.first_vertex + hole.new_vertices]
    assert np.allclose(new_v[:, 2], 0.0, atol=1e-9)
    new_f = out_f[hole.first_face:]
    assert np.all(topology.face_normals(out_v, new_f)[:, 2] > 0.99)
    assert topology.face_areas(out_v, new_f).sum() == pytest.approx(
        topology.face_areas(v, f).sum() - topology.face_areas(v, punched).sum())


def test_bi_laplacian_fairing_follows_curvature_better_than_laplacian():
    """A closed sphere with a cap removed: with no border kept, the hole closes, and the C1 patch
    stays closer to the sphere than the membrane (C0) one."""
    v, f = shapes.icosphere(4, 50.0)
    punched = punch_holes(v, f, [[0, 0, 50.0]], [40.0])
    errors, signed = {}, {}
    for planar in (True, False):
        for order in (1, 2):
            for weights in ("uniform", "cotangent"):
                options = HoleOptions(outer_border="none", fairing_order=order, fairing_weights=weights,
                                      max_diameter_mm=100, planar=planar)
                out_v, out_f, report = fill_holes(v, punched, options)
                assert len(report.filled) == 1 and find_boundary_loops(out_f, len(out_v)) == []
                assert report.filled[0].method == ("planar" if planar else "spatial")
                r = np.linalg.norm(out_v[len(v):], axis=1) - 50.0
                errors[planar, order, weights], signed[planar, order, weights] = np.abs(r).mean(), r.mean()
    for planar in (True, False):
        for weights in ("uniform", "cotangent"):
            assert errors[planar, 2, weights] < 0.3, errors
            assert errors[planar, 2, weights] < 0.25 * errors[planar, 1, weights], errors
    # a 40 mm cap of a 50 mm sphere: the 3D fairing sinks into it, the thin plate over the plane
    # bulges a little (the sphere's quartic term); both stay within 0.1 mm on average
    assert signed[False, 2, "cotangent"] < 0 < signed[True, 2, "cotangent"] < 0.1, signed


def test_each_island_keeps_its_own_border():
    a_v, a_f = grid_with_square_hole()
    b_v, b_f = grid_with_square_hole()
    v = np.vstack([a_v, b_v + [0, 0, 50.0]])
    f = np.vstack([a_f, b_f + len(a_v)])
    _, out_f, report = fill_holes(v, f, HoleOptions(outer_border="per_island"))
    assert len(report.borders) == 2 and len(report.filled) == 2
    _, _, largest_only = fill_holes(v, f)
    assert len(largest_only.borders) == 1 and len(largest_only.filled) == 3


def test_inputs_are_not_modified_and_trivial_meshes_pass_through():
    v, f = grid_with_square_hole()
    v_copy, f_copy = v.copy(), f.copy()
    fill_holes(v, f)
    assert np.array_equal(v, v_copy) and np.array_equal(f, f_copy)
    out_v, out_f, report = fill_holes(np.zeros((0, 3)), np.zeros((0, 3), int))
    assert len(out_v) == 0 and report.holes_found == 0
    closed_v, closed_f = shapes.icosphere(1)
    out_v, out_f, report = fill_holes(closed_v, closed_f)
    assert report.loops_found == 0 and np.array_equal(out_f, closed_f)
    with pytest.raises(ValueError, match="expected"):
        HoleOptions(outer_border="all")


def test_conjugate_gradient_matches_a_dense_solve():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(40, 40))
    spd = a @ a.T + 40 * np.eye(40)
    rows, cols = np.nonzero(spd)
    m = CooMatrix.build(rows, cols, spd[rows, cols], spd.shape)
    b = rng.normal(size=(40, 3))
    x, its = conjugate_gradient(m, b, inverse_diagonal=1 / m.diagonal(), tol=1e-12)
    assert np.allclose(x, np.linalg.solve(spd, b), atol=1e-9) and its < 40 * 3
    assert np.allclose((m @ m)(b), spd @ spd @ b)


def test_fairing_reproduces_a_plane_exactly():
    v, f = shapes.grid(10, 10)
    v[:, 2] = 0.3 * v[:, 0] - 0.2 * v[:, 1]
    inner = np.nonzero((v[:, 0] > 2) & (v[:, 0] < 7) & (v[:, 1] > 2) & (v[:, 1] < 7))[0]
    lifted = v.copy()
    lifted[inner, 2] += 5.0
    out, _ = fair(lifted, f, inner, order=2, weights="uniform")
    assert np.allclose(out, v, atol=1e-6)
    # cotangent weights come from the current shape: start in the plane, moved within it
    rng = np.random.default_rng(0)
    slid = v.copy()
    slid[inner, :2] += rng.uniform(-0.2, 0.2, (len(inner), 2))
    slid[inner, 2] = 0.3 * slid[inner, 0] - 0.2 * slid[inner, 1]
    out, _ = fair(slid, f, inner, order=2, weights="cotangent")
    assert np.allclose(out[:, 2], 0.3 * out[:, 0] - 0.2 * out[:, 1], atol=1e-6)


def test_progress_is_reported_and_a_false_answer_cancels():
    v, f = grid_with_square_hole()
    seen = []
    fill_holes(v, f, progress=lambda fraction, message: seen.append((fraction, message)))
    fractions = [s[0] for s in seen]
    assert fractions == sorted(fractions) and len(seen) >= 4 and seen[0][0] == 0.0
    with pytest.raises(Cancelled, match="cancelled at: refining"):
        fill_holes(v, f, progress=lambda fraction, message: not message.startswith("refining"))


def test_legacy_maxedgelen_skips_holes_bordered_by_longer_edges():
    v, f = shapes.grid(30, 30, spacing=1.0)
    punched = punch_holes(v, f, [[15.0, 15.0, 0.0]], [11.0])  # its border has 1 mm and 1.41 mm edges
    _, _, skipped = fill_holes(v, punched, HoleOptions(maxedgelen=1.2))
    assert len(skipped.skipped) == 1 and "maxedgelen 1.2 mm" in skipped.skipped[0].reason
    out_v, out_f, filled = fill_holes(v, punched, HoleOptions(maxedgelen=1.5))
    assert len(filled.filled) == 1
    e = topology.unique_edges(out_f[filled.holes[0].first_face:])
    assert np.linalg.norm(out_v[e[:, 0]] - out_v[e[:, 1]], axis=1).max() <= 1.5 * 1.5


def test_harmonic_fill_blends_rim_values_into_a_patch():
    from blender_addon.geometry.fairing import harmonic_fill

    v, f = shapes.grid(12, 12, spacing=1.0)
    punched = punch_holes(v, f, [[6.0, 6.0, 0.0]], [5.0])
    out_v, out_f, report = fill_holes(v, punched)
    (hole,) = report.filled
    colours = np.zeros((len(out_v), 4))
    colours[:len(v)] = np.c_[out_v[:len(v), 0] / 11.0, np.full(len(v), 0.5), np.zeros(len(v)), np.ones(len(v))]
    new = np.arange(hole.first_vertex, hole.first_vertex + hole.new_vertices)
    filled = harmonic_fill(colours, out_f[hole.first_face:], new)
    assert np.array_equal(filled[:len(v)], colours[:len(v)])
    # a linear ramp on the rim stays (close to) linear inside: red follows x, the rest is constant
    assert np.allclose(filled[new, 1:], [0.5, 0.0, 1.0])
    assert np.abs(filled[new, 0] - out_v[new, 0] / 11.0).max() < 0.05


def _edited_faces(out_f, report):
    return out_f[:report.filled[0].first_face] if report.filled else out_f


def test_rim_splits_leave_the_scanned_surface_exactly_as_it_was():
    from colmap_bridge.evaluate.distance import MeshDistance, sample_surface

    v, f, _ = rim_scan()
    out_v, out_f, report = fill_holes(v, f)
    rim = report.rim
    assert len(rim.split_t) >= 1, rim.to_dict()  # the 3 mm rim edge is cut near the 1 mm the rim has
    assert np.array_equal(out_v[:len(v)], v)  # original vertices unmoved
    # every split vertex is the point of its edge at its fraction
    at = len(v) + np.arange(len(rim.split_t))
    a, b, t = v[rim.split_edges[:, 0]], v[rim.split_edges[:, 1]], rim.split_t[:, None]
    assert np.all((t > 0) & (t < 1)) and np.abs(out_v[at] - ((1 - t) * a + t * b)).max() < 1e-12
    # each piece of a split face lies in that face's plane and the pieces tile it
    edited = _edited_faces(out_f, report)
    source = rim.face_source()
    assert len(source) == len(edited)
    split_faces = np.unique(rim.piece_of)
    for face in split_faces:
        pieces = edited[source == face]
        normal = topology.face_normals(v, f[face:face + 1])[0]
        assert np.abs((out_v[pieces] - v[f[face, 0]]) @ normal).max() < 1e-12
        assert topology.face_areas(out_v, pieces).sum() == pytest.approx(topology.face_areas(v, f[face:face + 1])[0],
                                                                         rel=1e-12)
        assert np.all(topology.face_normals(out_v, pieces) @ normal > 1 - 1e-12)
    # faces neither edited nor removed are the input's rows, in order
    untouched = ~np.isin(source, np.r_[rim.changed_faces, rim.piece_of])
    assert np.array_equal(edited[untouched], f[source[untouched]])
    # both ways, the edited scan and the input are the same surface (the merge's sliver aside)
    without_merge = ~np.isin(np.arange(len(f)), np.r_[rim.changed_faces, rim.removed_faces]) | np.isin(
        np.arange(len(f)), rim.piece_of)
    there, _ = sample_surface(v, f[without_merge], 0.1)
    assert MeshDistance(out_v, edited).query(there).max() < 1e-9
    back, _ = sample_surface(out_v, edited, 0.1)
    assert MeshDistance(v, f).query(back).max() <= rim.surface_change_mm + 1e-9


def test_a_tiny_rim_edge_is_merged_and_its_needle_goes():
    v, f, tiny = rim_scan()
    out_v, out_f, report = fill_holes(v, f)
    merged = report.rim.merged
    assert tiny in merged[:, 0] or tiny in merged[:, 1], report.rim.to_dict()
    assert report.rim.surface_change_mm <= 2e-3 * 1.0  # SURFACE_TOLERANCE of the 1 mm edges
    assert len(report.rim.removed_faces) == len(merged)  # one face between each merged pair
    gone = merged[:, 0]
    assert not np.isin(gone, out_f).any()  # the movers are left unused, every other vertex stays
    new = out_f[report.filled[0].first_face:]
    assert len(find_boundary_loops(out_f, len(out_v))) == 1
    assert topology.triangle_min_angles(out_v, new).min() >= 20
    # keeping the rim as it is, the 0.02 mm edge forces a needle
    kept_v, kept_f, kept = fill_holes(v, f, HoleOptions(edit_rims=False))
    assert not kept.rim.edited and np.array_equal(kept_f[:len(f)], f)
    assert topology.triangle_min_angles(kept_v, kept_f[len(f):]).min() < 5


def test_a_tiny_rim_edge_that_may_not_merge_is_trimmed_and_the_fill_covers_it():
    """The 0.02 mm rim edge's extra vertex 0.01 mm off the surface: a merge would move the surface
    5x the tolerance, so the faces around it are removed instead (geometry.rim_trim): it leaves the
    mesh, every other vertex and every face kept stays exactly as it was, and the fill that covers
    the trimmed faces has no needle and lies on the surface they had."""
    from colmap_bridge.evaluate.distance import MeshDistance, sample_surface

    v, f, tiny = rim_scan()
    v[tiny, 2] += 0.01
    out_v, out_f, report = fill_holes(v, f)
    rim = report.rim
    assert tiny in rim.trimmed and tiny not in rim.merged, rim.to_dict()
    assert not np.isin(rim.unused_vertices, out_f).any()
    assert np.array_equal(out_v[:len(v)], v)
    trimmed = np.setdiff1d(rim.removed_faces, rim.changed_faces)
    assert np.isin(f[trimmed], rim.trimmed).any(axis=1).all()  # trims remove stars of the trimmed vertices
    edited = _edited_faces(out_f, report)
    source = rim.face_source()
    untouched = ~np.isin(source, np.r_[rim.changed_faces, rim.piece_of])
    assert np.array_equal(edited[untouched], f[source[untouched]])
    new = out_f[report.filled[0].first_face:]
    assert len(find_boundary_loops(out_f, len(out_v))) == 1
    assert topology.triangle_min_angles(out_v, new).min() >= 20
    gone, _ = sample_surface(v, f[trimmed], 0.02)
    assert MeshDistance(out_v, out_f).query(gone).max() <= 0.02  # the trimmed star's 0.01 mm bump, refilled smooth
    kept_v, kept_f, _ = fill_holes(v, f, HoleOptions(edit_rims=False))
    assert topology.triangle_min_angles(kept_v, kept_f[len(f):]).min() < 5


def test_rim_edits_respect_the_faces_they_may_not_touch():
    v, f, tiny = rim_scan()
    out_v, out_f, report = fill_holes(v, f, editable_faces=np.zeros(len(f), bool))
    assert not report.rim.edited and np.array_equal(out_f[:len(f)], f)
    with pytest.raises(ValueError, match="editable_faces"):
        fill_holes(v, f, editable_faces=np.zeros(3, bool))


def test_rim_edits_never_grow_a_hole_past_the_size_limits():
    """rim_scan's hole has 24 boundary edges: with max_edges at that, its trim (which lengthens the
    loop) would leave it too long to fill, wider than it was; so no edit is made and it is filled."""
    v, f, tiny = rim_scan()
    v[tiny, 2] += 0.01
    loop = min(find_boundary_loops(f, len(v)), key=len)
    _, _, free = fill_holes(v, f)
    assert len(free.rim.trimmed) and free.holes[0].stats.edge_count > len(loop)
    out_v, out_f, report = fill_holes(v, f, HoleOptions(max_edges=len(loop)))
    assert len(report.filled) == 1 and len(find_boundary_loops(out_f, len(out_v))) == 1
    assert not report.rim.edited and np.array_equal(out_f[:len(f)], f)


def test_relocation_moves_a_needles_apex_without_turning_a_triangle_over():
    """A fan whose free centre sits far off a short rim edge: moved, its triangles' smallest angle
    grows, no triangle turns over, the rim stays where it was."""
    from blender_addon.geometry.refine import relocate_for_angles

    ring = np.array([[0.0, 0.0], [0.3, 0.0], [1.2, 0.6], [1.0, 1.5], [-0.6, 1.6], [-1.0, 0.6]])
    points = np.c_[np.vstack([ring, [0.2, 1.3]]), np.zeros(7)]
    faces = np.array([[k, (k + 1) % 6, 6] for k in range(6)])
    before = topology.triangle_min_angles(points, faces).min()
    after_points, after_faces = relocate_for_angles(points, faces, n_fixed=6)
    assert np.array_equal(after_faces, faces)  # a free vertex to move: nothing split
    after = topology.triangle_min_angles(after_points, faces).min()
    assert np.array_equal(after_points[:6], points[:6]) and not np.allclose(after_points[6], points[6])
    assert after > before + 5, (before, after)
    assert np.all(topology.face_normals(after_points, faces)[:, 2] > 0)


def test_a_needle_between_three_rim_vertices_is_split_and_its_new_vertex_moved():
    """Rim vertices 0, 1 (0.2 apart) and 3 make a needle with no free vertex: its longer interior
    edge at the needle's apex is split, the new vertex moved, every triangle stays counter-clockwise
    and the patch still tiles the same polygon."""
    from blender_addon.geometry.refine import relocate_for_angles

    rim = np.array([[0.0, 0.0], [0.2, 0.0], [0.9, 0.7], [0.1, 1.3], [-0.8, 0.6]])
    points = np.c_[rim, np.zeros(5)]
    faces = np.array([[0, 1, 3], [1, 2, 3], [0, 3, 4]])
    before = topology.triangle_min_angles(points, faces).min()
    out_p, out_f = relocate_for_angles(points, faces, n_fixed=5)
    assert len(out_p) == 6 and len(out_f) == 5 and np.array_equal(out_p[:5], points)
    assert np.all(topology.face_normals(out_p, out_f)[:, 2] > 0)
    assert topology.face_areas(out_p, out_f).sum() == pytest.approx(topology.face_areas(points, faces).sum())
    assert topology.triangle_min_angles(out_p, out_f).min() > before + 5
