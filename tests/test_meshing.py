"""Poisson meshing and trimming against the sample's true surface (no matching involved: the cloud is
sampled from the ground truth, so every error measured is the mesher's)."""
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from colmap_bridge import load_capture
from colmap_bridge.evaluate import sample_surface, score_mesh
from colmap_bridge.fusion.cloud import FusedCloud, write_fused
from colmap_bridge.workspace import View
from colmap_bridge.meshing import MeshingOptions, check_topology, mesh_cloud, poisson_depth
from colmap_bridge.meshing.refine import surface_offsets
from colmap_bridge.meshing.topology import make_manifold, nonmanifold, subdivide_midpoints
from colmap_bridge.meshio import read_ply
from samples.generator.ground_truth import ensure_ground_truth

SAMPLE = Path(__file__).resolve().parents[1] / "samples" / "face_rig"
SPACING = 0.8  # sample spacing; the cloud's nearest-neighbour spacing is about half


@pytest.fixture(scope="module")
def truth():
    gt = read_ply(ensure_ground_truth(SAMPLE) / "ground_truth" / "frame_000" / "mesh.ply")
    gv = np.stack([gt["vertex"][k] for k in "xyz"], axis=1).astype(np.float64)
    gf = gt["face"]["vertex_indices"].astype(np.int64)
    rig = load_capture(SAMPLE).rig
    views = [View(c.name, c.K, c.rotation, c.translation, c.width, c.height) for c in rig.stereo_cameras]
    return gv, gf, gt["face"]["stereo_views"], views


def cloud_from_truth(gv, gf, faces_mask, views, spacing=SPACING, noise=0.03, seed=0) -> FusedCloud:
    rng = np.random.default_rng(seed)
    pts, tri = sample_surface(gv, gf[faces_mask], spacing, seed=seed)
    f = gf[faces_mask][tri]
    n = np.cross(gv[f[:, 1]] - gv[f[:, 0]], gv[f[:, 2]] - gv[f[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    towards = np.mean([v.centre for v in views], axis=0) - pts
    n *= np.sign(np.einsum("ij,ij->i", n, towards))[:, None]
    pts = pts + n * rng.normal(0, noise, (len(pts), 1))
    return FusedCloud(pts, n, np.full((len(pts), 3), 128, np.uint8), np.zeros(len(pts) + 1, np.int64),
                      np.zeros(0, np.uint32))


@pytest.fixture(scope="module")
def meshed(truth, tmp_path_factory):
    gv, gf, sv, views = truth
    cloud = cloud_from_truth(gv, gf, sv >= 2, views)
    folder = tmp_path_factory.mktemp("mesh")
    write_fused(folder / "fused.ply", cloud)
    stats = mesh_cloud(folder / "fused.ply", folder / "mesh.ply", views)
    ply = read_ply(folder / "mesh.ply")
    v = np.stack([ply["vertex"][k] for k in "xyz"], axis=1)
    return cloud, v, ply["face"]["vertex_indices"].astype(np.int64), stats, ply


def test_trimmed_mesh_matches_the_true_surface(truth, meshed):
    gv, gf, sv, _ = truth
    _, v, f, stats, _ = meshed
    s = score_mesh(v, f, gv, gf, tolerance_mm=1.0, gt_visible_faces=sv >= 2, sample_spacing_mm=0.6)
    assert s.accuracy_mm < 0.06, s  # measured 0.03 with 0.03 mm of point noise
    assert s.accuracy90_mm < 0.12, s
    assert s.recall_pct > 97.0, s  # completeness within 1 mm over what two stereo cameras see
    assert stats["topology"]["manifold"] and stats["topology"]["parts"] == 1, stats


def test_unobserved_surface_is_cut_away(truth, meshed):
    gv, gf, sv, _ = truth
    cloud, v, f, stats, _ = meshed
    d, _ = cKDTree(cloud.xyz).query(v)
    assert d.max() <= stats["trim_distance_mm"] * 1.001
    # the closed Poisson surface would wrap the whole head (several times the observed area); only
    # the observed part, plus the border strip the trim distance allows (measured +9 %), may stay
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum()
    g = gf[sv >= 2]
    observed = 0.5 * np.linalg.norm(np.cross(gv[g[:, 1]] - gv[g[:, 0]], gv[g[:, 2]] - gv[g[:, 0]]), axis=1).sum()
    assert 0.97 * observed < area < 1.15 * observed, (area, observed)
    assert stats["removed_faces"]["unsupported"] > 0


def test_mesh_file_has_normals_colours_and_faces_towards_the_cameras(truth, meshed):
    _, _, _, views, = truth[0], truth[1], truth[2], truth[3]
    _, v, f, _, ply = meshed
    for k in ("nx", "ny", "nz", "red", "green", "blue"):
        assert k in ply["vertex"]
    n = np.stack([ply["vertex"][k] for k in ("nx", "ny", "nz")], axis=1)
    towards = np.mean([c.centre for c in views], axis=0) - v
    assert np.mean(np.einsum("ij,ij->i", n, towards) > 0) > 0.97
    tri = v[f]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.mean(np.einsum("ij,ij->i", fn, towards[f[:, 0]]) > 0) > 0.97  # winding agrees with the normals


def test_outlier_cluster_leaves_no_bubble(truth, tmp_path):
    gv, gf, sv, views = truth
    cloud = cloud_from_truth(gv, gf, sv >= 3, views, spacing=0.8)
    rng = np.random.default_rng(1)
    centre = cloud.xyz.mean(axis=0) + np.array([0, 0, 60.0])  # a floater in front of the face
    blob = centre + rng.normal(0, 1.0, (400, 3))
    normals = blob - centre
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    both = FusedCloud(np.vstack([cloud.xyz, blob]), np.vstack([cloud.normals, normals]),
                      np.full((len(cloud) + len(blob), 3), 128, np.uint8), np.zeros(len(cloud) + len(blob) + 1, np.int64),
                      np.zeros(0, np.uint32))
    write_fused(tmp_path / "fused.ply", both)
    stats = mesh_cloud(tmp_path / "fused.ply", tmp_path / "mesh.ply", views)
    ply = read_ply(tmp_path / "mesh.ply")
    v = np.stack([ply["vertex"][k] for k in "xyz"], axis=1)
    assert np.linalg.norm(v - centre, axis=1).min() > 10.0
    assert stats["topology"]["parts"] == 1 and stats["removed_faces"]["small_parts"] > 0


def test_poisson_depth_follows_the_point_spacing():
    pts = np.random.default_rng(0).uniform(0, 200, (1000, 3))
    o = MeshingOptions()
    d = poisson_depth(pts, 0.4, o)
    assert poisson_depth(pts, 0.2, o) == d + 1
    assert poisson_depth(pts, 0.8, o) == d - 1
    assert poisson_depth(pts, 1e-6, o) == o.max_depth and poisson_depth(pts, 1e3, o) == o.min_depth
    assert poisson_depth(pts, 0.4, MeshingOptions(depth=9)) == 9


def test_topology_checks_and_repairs():
    tetra = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]])
    v = np.random.default_rng(0).random((7, 3))
    t = check_topology(v[:4], tetra)
    assert t.manifold and t.euler_characteristic == 2 and t.boundary_edges == 0 and t.parts == 1
    fin = np.vstack([tetra, [[0, 1, 4]]])  # a third face on edge 0-1
    bad_faces, _ = nonmanifold(fin, 5)
    assert bad_faces.sum() == 3
    bowtie = np.array([[0, 1, 2], [0, 3, 4], [3, 5, 4], [1, 6, 2]])  # two fans meet at vertex 0 only
    _, bad_vertices = nonmanifold(bowtie, 7)
    assert np.nonzero(bad_vertices)[0].tolist() == [0]
    fixed, removed = make_manifold(bowtie, 7)
    assert removed == 2 and check_topology(v, fixed).manifold


def _mesh_and_score(truth, folder, options):
    gv, gf, sv, views = truth
    stats = mesh_cloud(folder / "fused.ply", folder / "mesh.ply", views, options)
    ply = read_ply(folder / "mesh.ply")
    v = np.stack([ply["vertex"][k] for k in "xyz"], axis=1)
    f = ply["face"]["vertex_indices"].astype(np.int64)
    return score_mesh(v, f, gv, gf, tolerance_mm=1.0, gt_visible_faces=sv >= 2, sample_spacing_mm=0.6), stats


def test_refinement_recovers_what_coarse_poisson_smooths(truth, tmp_path):
    """At octree depth 6 (3.6 mm cells on the sample) Poisson rounds off the nose, lips and brow: the
    refinement puts the mesh back onto the points. Measured: 90 % of the mesh within 0.030 mm refined,
    0.20 mm not; mean 0.076 against 0.120 mm (the rest is the trimmed border strip, which no point holds)."""
    gv, gf, sv, views = truth
    write_fused(tmp_path / "fused.ply", cloud_from_truth(gv, gf, sv >= 2, views))
    refined, stats = _mesh_and_score(truth, tmp_path, MeshingOptions(depth=6))
    plain, _ = _mesh_and_score(truth, tmp_path, MeshingOptions(depth=6, refine=False))
    assert refined.accuracy90_mm < 0.06 and refined.accuracy_mm < 0.09 and refined.recall_pct > 97.0, refined
    assert plain.accuracy90_mm > 2 * refined.accuracy90_mm, (plain, refined)  # what the test would see without it
    assert stats["refine"]["subdivisions"] >= 1 and stats["refine"]["moved_pct"] > 80, stats
    assert stats["topology"]["manifold"] and stats["topology"]["parts"] == 1, stats


def test_surface_offsets_fit_a_curved_surface_and_ignore_the_other_side():
    """Vertices 0.3 mm outside a 20 mm sphere of noisy points move onto it without the curvature bias a
    plane fit has (about r^2 / 4R = 0.01 mm at these neighbourhoods); the sphere's inside, 0.4 mm
    below and facing the other way (a lip's back, a nostril's wall), does not pull; a vertex far
    from any point is not supported."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(3)
    dirs = rng.normal(size=(60000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    outer = 20.0 * dirs + rng.normal(0, 0.02, (len(dirs), 1)) * dirs
    inner = 19.6 * dirs[::2]
    points = np.vstack([outer, inner])
    normals = np.vstack([dirs, -dirs[::2]])
    probe = rng.normal(size=(500, 3))
    probe /= np.linalg.norm(probe, axis=1, keepdims=True)
    vertices = np.vstack([20.3 * probe, [[0.0, 0.0, 40.0]]])
    vnormals = np.vstack([probe, [[0.0, 0.0, 1.0]]])
    offset, supported = surface_offsets(vertices, vnormals, points, normals, cKDTree(points), radius_mm=2.0,
                                        neighbours=24, min_points=10, max_normal_angle_deg=60.0)
    assert supported[:-1].all() and not supported[-1]
    err = np.linalg.norm(vertices[:-1] + offset[:-1, None] * vnormals[:-1], axis=1) - 20.0
    assert abs(err.mean()) < 0.003 and np.abs(err).mean() < 0.015 and np.abs(err).max() < 0.06, (err.mean(), np.abs(err).max())


def test_midpoint_subdivision_keeps_a_closed_manifold():
    tetra = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]])
    v = np.random.default_rng(0).random((4, 3))
    v2, f2 = subdivide_midpoints(v, tetra)
    t = check_topology(v2, f2)
    assert len(v2) == 10 and len(f2) == 16 and t.manifold and t.euler_characteristic == 2 and t.boundary_edges == 0
    n0 = np.cross(v[tetra[:, 1]] - v[tetra[:, 0]], v[tetra[:, 2]] - v[tetra[:, 0]])
    n1 = np.cross(v2[f2[:, 1]] - v2[f2[:, 0]], v2[f2[:, 2]] - v2[f2[:, 0]])
    assert np.all(np.einsum("ij,ij->i", np.tile(n0, (4, 1)), n1) > 0)  # winding kept (children of face i at i + 4k)
