"""Texturing core (numpy, no Blender): rasteriser, cameras, visibility, atlas, bake, levelling, fill."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from blender_addon.texturing import quality
from blender_addon.texturing.atlas import AtlasOptions, atlas_from_corner_uv, make_atlas, rasterize_atlas
from blender_addon.texturing.bake import BakeOptions, bake
from blender_addon.texturing.cameras import load_cameras, read_photo
from blender_addon.errors import ReconstructionError, TexturingError
from blender_addon.texturing.fill import dilate, push_pull, push_pull_points
from blender_addon.texturing.image import erode_distance, linear_to_srgb, photo_to_linear, srgb_to_linear
from blender_addon.texturing.raster import coverage, depth_buffer, fragments
from blender_addon.texturing.visibility import project_points, render_depth

from .fixtures.texture_scene import bridge_camera, face_bake, face_mesh, face_surface, face_workspace, texture_cameras


# --- rasteriser -------------------------------------------------------------------------------

def test_fragments_cover_exactly_the_pixel_centres_inside():
    xy = np.array([[0.2, 0.3], [9.7, 1.1], [3.3, 8.9]])
    frag = next(fragments(xy, np.array([[0, 1, 2]]), 12, 12))
    rows, cols = np.divmod(frag.pixel, 12)
    # brute force: every pixel centre against the triangle's edges
    yy, xx = np.mgrid[0:12, 0:12] + 0.5
    def side(a, b):
        return (b[0] - a[0]) * (yy - a[1]) - (b[1] - a[1]) * (xx - a[0])
    s = [side(xy[0], xy[1]), side(xy[1], xy[2]), side(xy[2], xy[0])]
    inside = ((s[0] >= 0) & (s[1] >= 0) & (s[2] >= 0)) | ((s[0] <= 0) & (s[1] <= 0) & (s[2] <= 0))
    assert set(zip(rows.tolist(), cols.tolist())) == set(zip(*np.nonzero(inside)))
    # barycentrics reproduce the pixel centre
    centre = frag.bary @ xy
    assert np.allclose(centre, np.stack([cols + 0.5, rows + 0.5], axis=1), atol=1e-4)


def test_coverage_of_a_tiling_claims_each_pixel_once_and_grows_past_outlines():
    xy = np.array([[1.0, 1.0], [15.0, 1.0], [15.0, 15.0], [1.0, 15.0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    pixel, tri, bary = coverage(xy, faces, 16, 16)
    assert len(pixel) == len(np.unique(pixel)) == 14 * 14
    assert np.allclose(bary.sum(axis=1), 1, atol=1e-5)
    grown, _, gbary = coverage(xy, faces, 16, 16, border=np.array([True, True]), grow=1.5)
    assert set(pixel) < set(grown) and len(grown) == 16 * 16
    assert (gbary < -0.01).any()  # extrapolated beyond the outline


def test_depth_buffer_agrees_with_the_bridge_zbuffer():
    from colmap_bridge.evaluate.raster import rasterize

    v, f = face_mesh()
    cams, _ = texture_cameras()
    for cam in cams:
        ours = render_depth(cam, v, f)
        depth, ids = rasterize(bridge_camera(cam), v, f)
        both = (ids >= 0) & (ours.triangle >= 0)
        assert (ids >= 0).sum() == pytest.approx((ours.triangle >= 0).sum(), rel=2e-3)
        assert (ids[both] == ours.triangle[both]).mean() > 0.995
        assert np.median(np.abs(depth[both] - ours.depth[both])) < 1e-3  # mm


# --- cameras ----------------------------------------------------------------------------------

def test_cameras_from_the_undistorted_workspace_project_like_pycolmap():
    import pycolmap

    ws = face_workspace()
    cams = load_cameras(ws, role="texture")
    assert [c.name for c in cams] == ["1C", "2C"]
    assert len(load_cameras(ws, role=None)) == 6
    rec = pycolmap.Reconstruction(str(ws / "sparse"))
    v, _ = face_mesh()
    pts = v[::500]
    for cam in cams:
        image = next(im for im in rec.images.values() if f"_{cam.name}_" in im.name)
        expected = rec.cameras[image.camera_id].img_from_cam(
            (np.asarray(image.cam_from_world().matrix()) @ np.c_[pts, np.ones(len(pts))].T).T)
        uv, z = cam.project(pts)
        assert np.abs(uv - expected).max() < 1e-6 and (z > 0).all()
        assert read_photo(cam).shape == (cam.height, cam.width, 3)


def test_camera_errors_name_file_and_field(tmp_path):
    ws = face_workspace()
    # the distorted model beside the dense one has OPENCV cameras: refused, not silently used
    fake = tmp_path / "ws"
    shutil.copytree(ws / "distorted" / "sparse", fake / "sparse")
    with pytest.raises(TexturingError, match=r"sparse.*model.*OPENCV.*PINHOLE"):
        load_cameras(fake)
    with pytest.raises(ReconstructionError, match="cameras.bin"):
        load_cameras(tmp_path / "nothing")
    cam = load_cameras(ws)[0]
    small = tmp_path / "small.png"
    import cv2

    cv2.imwrite(str(small), np.zeros((10, 12, 3), np.uint8))
    with pytest.raises(TexturingError, match=r"small.png: field .size.: image is 12x10"):
        read_photo(cam, small)
    (fake / "workspace.json").write_text("{not json")
    with pytest.raises(ReconstructionError, match="workspace.json"):
        load_cameras(fake)


# --- visibility -------------------------------------------------------------------------------

def _bridge_visibility(cam, surface, faces):
    """Independent visibility of each texel: the bridge's numba z-buffer (exact ray depths)."""
    from colmap_bridge.evaluate.raster import rasterize

    depth, ids = rasterize(bridge_camera(cam), *face_mesh())
    uv, z = cam.project(surface.position.astype(np.float64))
    col, row = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    ok = (col >= 0) & (row >= 0) & (col < cam.width) & (row < cam.height) & (z > 0)
    hit = np.full(len(z), -1)
    hit[ok] = ids[row[ok], col[ok]]
    d = np.full(len(z), np.inf)
    d[ok] = np.where(hit[ok] >= 0, depth[row[ok], col[ok]], np.inf)
    # seen: the pixel shows the texel's own triangle or one sharing a vertex with it
    fa, fb = faces[surface.triangle], faces[np.maximum(hit, 0)]
    same = (hit >= 0) & (fa[:, :, None] == fb[:, None, :]).any(axis=(1, 2))
    hidden = z - d > 3.0  # clearly behind the surface the camera sees (mm)
    return same, hidden


def test_visibility_matches_the_bridge_zbuffer_and_coverage_is_at_least_99_percent():
    v, f = face_mesh()
    atlas, surface, cams, photos, result = face_bake()
    textured = result.textured.ravel()[surface.pixel]
    report = {}
    for cam, samples in zip(cams, result.samples):
        seen, hidden = _bridge_visibility(cam, surface, f)
        ours = np.zeros(len(seen), bool)
        ours[samples.texel] = True
        weight = np.zeros(len(seen))
        weight[samples.texel] = samples.weight
        # At grazing angles a pixel-centre depth says little about a point inside the pixel, so
        # "hidden" is judged where the surface faces the camera (cos > 0.15) and by weight.
        proj = project_points(render_depth(cam, v, f), surface.position, surface.normal)
        facing = np.abs(proj.cos) > 0.15  # the true mesh winds inwards: the side does not matter here
        report[cam.name] = {"seen": int(seen.sum()), "textured_of_seen": float(textured[seen].mean()),
                            "ours_of_seen": float(ours[seen].mean()),
                            "ours_but_hidden_facing": float(hidden[ours & facing].mean()),
                            "weight_on_hidden": float(weight[hidden].sum() / weight.sum())}
        assert textured[seen].mean() >= 0.99, report
        assert ours[seen].mean() >= 0.99, report
        assert report[cam.name]["ours_but_hidden_facing"] < 1e-3, report  # no texel coloured from an occluder
        assert report[cam.name]["weight_on_hidden"] < 1e-4, report
    print(json.dumps(report))


# --- bake quality -----------------------------------------------------------------------------

def _subject_mask(cam, erode_px=3):
    from colmap_bridge.evaluate.raster import rasterize

    _, ids = rasterize(bridge_camera(cam), *face_mesh())
    return erode_distance(ids >= 0, erode_px) >= erode_px


def test_reprojected_bake_matches_each_photo():
    """numpy reference renderer (ray-cast, bilinear lookup); the Cycles render is test_texture_cycles."""
    v, f = face_mesh()
    atlas, surface, cams, photos, result = face_bake()
    for cam, photo in zip(cams, photos):
        render, covered = quality.render_atlas(cam, v, f, atlas, result.image)
        mask = _subject_mask(cam) & covered
        value = quality.psnr(linear_to_srgb(render), photo / 255.0, mask)
        print(cam.name, f"numpy re-projection PSNR {value:.2f} dB over {mask.sum()} pixels")
        assert value >= 40.0


def test_no_seam_across_chart_borders():
    atlas, surface, cams, photos, result = face_bake()
    scores = quality.seam_scores(atlas, linear_to_srgb(result.image))
    seen = np.zeros(len(atlas.faces), bool)
    seen[surface.triangle[result.textured.ravel()[surface.pixel]]] = True
    seen_scores = quality.seam_scores(atlas, linear_to_srgb(result.image), triangles=seen)
    print(json.dumps({"all": scores, "seen": seen_scores}))
    assert scores["seam_edges"] > 500
    for s in (scores, seen_scores):
        assert s["seam_mean"] <= s["interior_mean"]
        assert s["seam_p95"] <= s["interior_p95"]


def test_unseen_texels_are_filled_not_black_and_gutter_is_padded():
    atlas, surface, cams, photos, result = face_bake()
    chart = result.chart
    unseen = chart & ~result.textured
    assert unseen.sum() > 0.1 * chart.sum()  # the back of the head: no texture camera sees it
    assert result.image[unseen].min() > 0.05
    # texels seen and unseen meet without a step: horizontally adjacent chart texels
    img, t = result.image, result.textured
    both = chart[:, :-1] & chart[:, 1:]
    step = np.abs(img[:, :-1] - img[:, 1:]).mean(axis=2)
    boundary = step[both & (t[:, :-1] != t[:, 1:])].mean()
    inside = step[both & t[:, :-1] & t[:, 1:]].mean()
    print(f"step between neighbouring texels: seen|unseen boundary {boundary:.5f}, inside seen {inside:.5f}")
    assert boundary < 3 * inside + 0.002
    # padding: texels right outside the charts hold chart colours, not black
    gutter = ~chart & (erode_distance(~chart, 2) <= 2)
    assert result.image[gutter].min() > 0.02


def test_stats_are_consistent():
    atlas, surface, cams, photos, result = face_bake()
    s = result.stats
    assert s["chart_texels"] == len(surface.pixel)
    assert s["textured_texels"] == int(result.textured.sum())
    assert set(s["cameras"]) == {"1C", "2C"}
    for name, c in s["cameras"].items():
        assert 0.2 < c["visible_fraction"] < 0.6
    # unperturbed sample: cameras agree to photo noise; levelling must not make it worse
    d = s["camera_disagreement"]
    assert d["before"] < 0.006 and d["after_local"] <= d["before"] * 1.01
    json.dumps(s)


def _perturbed(photo, gain, offset, tilt):
    """A photo with another exposure/white balance (gain, offset) and a left-right falloff."""
    lin = photo_to_linear(photo)
    x = np.linspace(-1, 1, photo.shape[1], dtype=np.float32)[None, :, None]
    lin = lin * np.asarray(gain, np.float32) * (1 + tilt * x) + np.float32(offset)
    return np.round(linear_to_srgb(lin) * 255).astype(np.uint8)


def test_global_levelling_recovers_an_exposure_and_white_balance_difference():
    v, f = face_mesh()
    atlas, surface = face_surface(512)
    cams, photos = texture_cameras()
    gain = np.array([1.25, 1.1, 0.9])
    changed = [photos[0], _perturbed(photos[1], gain, 0.0, 0.0)]
    result = bake(v, f, surface, cams, changed, BakeOptions(level_local=False))
    g = np.array([result.stats["cameras"][n]["gain"] for n in ("1C", "2C")])
    print("fitted gain ratio 2C/1C", g[1] / g[0], "expected", 1 / gain)
    assert np.allclose(g[1] / g[0], 1 / gain, rtol=0.02)
    # back to the unperturbed pair's disagreement, which is the photos' noise and detail (0.00562 since
    # the import resamples the texture images without blur; measured 0.00608 after levelling)
    same = bake(v, f, surface, cams, photos, BakeOptions(level_local=False)).stats["camera_disagreement"]["before"]
    assert result.stats["camera_disagreement"]["after_global"] < 1.1 * same


def test_levelling_removes_exposure_and_falloff_differences_between_cameras():
    v, f = face_mesh()
    atlas, surface = face_surface(512)
    cams, photos = texture_cameras()
    changed = [photos[0], _perturbed(photos[1], [1.25, 1.1, 0.9], 0.004, 0.15)]
    off = bake(v, f, surface, cams, changed, BakeOptions(level_global=False, level_local=False))
    glob = bake(v, f, surface, cams, changed, BakeOptions(level_local=False))
    full = bake(v, f, surface, cams, changed)
    base = bake(v, f, surface, cams, photos)
    d0 = off.stats["camera_disagreement"]["before"]
    d1 = glob.stats["camera_disagreement"]["after_global"]
    d2 = full.stats["camera_disagreement"]["after_local"]
    d_base = base.stats["camera_disagreement"]["after_local"]
    print(f"camera disagreement (linear): unperturbed {d_base:.5f}; perturbed: none {d0:.5f}, global {d1:.5f}, "
          f"global+local {d2:.5f}")
    assert d1 < 0.5 * d0 and d2 < 0.8 * d1
    assert d2 < 1.5 * d_base


# --- fill -------------------------------------------------------------------------------------

def test_push_pull_keeps_known_texels_and_fills_smoothly():
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:64, 0:80] / 64.0
    truth = np.stack([xx, yy, 0.5 + 0 * xx], axis=2).astype(np.float32)
    known = rng.random((64, 80)) < 0.05
    filled = push_pull(np.where(known[..., None], truth, 0), known)
    assert np.array_equal(filled[known], truth[known])
    assert np.abs(filled - truth)[~known].mean() < 0.05  # a linear ramp is recovered closely
    const = push_pull(np.where(known[..., None], 0.3, 0).astype(np.float32), known)
    assert np.allclose(const, 0.3, atol=1e-5)


def test_push_pull_points_is_continuous_in_3d():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(5000, 3))
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    colour = np.stack([pts[:, 0], pts[:, 1] * 0 + 0.5, pts[:, 2]], axis=1) * 0.5 + 0.5
    known = pts[:, 2] > 0  # one hemisphere known
    out = push_pull_points(pts[known], colour[known], pts[~known], cell=0.05)
    assert out.shape == ((~known).sum(), 3) and np.isfinite(out).all()
    near = np.abs(pts[~known, 2]) < 0.05
    # next to the known hemisphere, filled colours continue the known ones
    assert np.abs(out[near] - colour[~known][near]).mean() < 0.08


def test_dilate_grows_by_exact_steps_with_neighbour_means():
    img = np.zeros((9, 9, 3), np.float32)
    known = np.zeros((9, 9), bool)
    known[4, 4] = True
    img[4, 4] = 1.0
    out, grown = dilate(img, known, 2)
    assert grown.sum() == 25 and np.allclose(out[grown], 1.0)
    assert not grown[1, 1] and out[1, 1].max() == 0


# --- atlas ------------------------------------------------------------------------------------

def test_xatlas_atlas_on_a_small_mesh():
    from samples.generator.subjects import sphere_grid

    d, f = sphere_grid(16, 32)
    v = d * 50.0
    atlas = make_atlas(v, f, AtlasOptions(resolution=256, padding=3))
    assert atlas.faces.shape == f.shape
    assert np.allclose(v[atlas.vertex_map[atlas.faces]], v[f])  # same triangles, same order
    assert atlas.uv.min() >= 0 and atlas.uv.max() <= 1
    surface = rasterize_atlas(atlas, v, f)
    # charts do not overlap: per-triangle fragments never claim a texel twice
    claims = np.concatenate([fr.pixel for fr in fragments(atlas.texel_xy(), atlas.faces, 256, 256)])
    interior = np.unique(claims, return_counts=True)
    assert (interior[1] > 1).mean() < 0.02  # only texel centres on shared edges
    assert np.abs(np.linalg.norm(surface.position, axis=1) - 50).max() < 1.5
    same = atlas_from_corner_uv(f, atlas.corner_uv, 256)
    assert np.allclose(same.uv[same.faces], atlas.uv[atlas.faces])
    with pytest.raises(TexturingError, match="faces"):
        make_atlas(v, f + len(v))


def test_srgb_round_trip():
    x = np.linspace(0, 1, 1001, dtype=np.float32)
    assert np.abs(linear_to_srgb(srgb_to_linear(x)) - x).max() < 1e-5
    assert np.allclose(photo_to_linear(np.arange(256, dtype=np.uint8)), srgb_to_linear(np.arange(256) / 255))


def test_texture_mesh_pipeline_reports_progress_quality_and_cancels():
    from dataclasses import replace

    from blender_addon.texturing import Cancelled, TextureOptions, texture_mesh

    from .fixtures.texture_scene import face_atlas

    v, f = face_mesh()
    atlas = replace(face_atlas(), resolution=256)
    seen = []
    result = texture_mesh(face_workspace(), v, f, TextureOptions(), atlas=atlas,
                          progress=lambda fraction, stage: seen.append((fraction, stage)))
    fractions = [s[0] for s in seen]
    assert fractions == sorted(fractions) and fractions[0] == 0.0 and fractions[-1] == 1.0
    assert [c.name for c in result.cameras] == ["1C", "2C"]
    assert set(result.quality["psnr_db"]) == {"1C", "2C"}
    assert min(result.quality["psnr_db"].values()) > 35  # a 256^2 atlas: coarser, still close
    json.dumps(result.quality)
    with pytest.raises(Cancelled):
        texture_mesh(face_workspace(), v, f, atlas=atlas, progress=lambda fraction, stage: not stage.startswith("sample"))


def test_weights_prefer_the_sharper_and_the_more_frontal_view():
    from blender_addon.texturing.image import box_mean

    v, f = face_mesh()
    atlas, surface = face_surface(256)
    cams, photos = texture_cameras()
    blurred = np.stack([box_mean(photos[1][..., c], 3) for c in range(3)], axis=2).round().astype(np.uint8)

    def overlap_weights(ph):
        r = bake(v, f, surface, cams, ph, BakeOptions(level_global=False, level_local=False), keep_samples=True)
        a, b = r.samples
        both, ia, ib = np.intersect1d(a.texel, b.texel, return_indices=True)
        return a, b, ia, ib

    a, b, ia, ib = overlap_weights(photos)
    sharp_ratio = np.median(b.weight[ib] / a.weight[ia])
    a2, b2, ia2, ib2 = overlap_weights([photos[0], blurred])
    blur_ratio = np.median(b2.weight[ib2] / a2.weight[ia2])
    print(f"median weight 2C/1C on shared texels: sharp {sharp_ratio:.3f}, 2C blurred {blur_ratio:.3f}")
    assert blur_ratio < 0.6 * sharp_ratio
    # the more frontal camera weighs more: where 1C looks at the surface more squarely than 2C
    proj = [project_points(render_depth(c, v, f), surface.position, surface.normal) for c in cams]
    cos_a, cos_b = np.abs(proj[0].cos[a.texel[ia]]), np.abs(proj[1].cos[b.texel[ib]])
    frontal_a = cos_a > cos_b + 0.3
    assert frontal_a.sum() > 50 and (a.weight[ia][frontal_a] > b.weight[ib][frontal_a]).mean() > 0.95


# --- orientation and true visibility (issue 20) -----------------------------------------------

def test_winding_is_made_consistent_and_outward_from_the_cameras():
    from blender_addon.geometry import shapes, topology
    from blender_addon.texturing.orientation import consistent_winding, oriented_faces

    v, f = face_mesh()
    assert shapes.signed_volume(v, f) < 0  # the generator winds its triangles inwards
    rng = np.random.default_rng(0)
    scrambled = np.where((rng.random(len(f)) < 0.3)[:, None], f[:, ::-1], f)
    flip, piece = consistent_winding(scrambled, len(v))
    fixed = np.where(flip[:, None], scrambled[:, ::-1], scrambled)
    a, _ = topology.half_edges(fixed)
    h1, h2 = topology.edge_groups(fixed, len(v)).pairs()
    assert (a[h1] != a[h2]).all() and len(np.unique(piece)) == 1  # every shared edge run both ways
    cams, _ = texture_cameras()
    out, report = oriented_faces(v, scrambled, [render_depth(c, v, scrambled) for c in cams])
    assert shapes.signed_volume(v, out) == pytest.approx(-shapes.signed_volume(v, f))  # outwards now
    assert report["pieces"] == 1 and report["pieces_turned"] in (0, 1)


def test_no_texel_takes_colour_from_a_camera_it_faces_away_from():
    """Visibility is one-sided: the texels each camera colours lie on triangles facing it (outward
    winding), and not behind the surface it sees (the bridge's z-buffer test above)."""
    from blender_addon.geometry import topology

    v, f = face_mesh()
    atlas, surface, cams, photos, result = face_bake()
    outward = -topology.face_normals(v, f)  # the true mesh winds inwards
    for cam, s in zip(cams, result.samples):
        p = surface.position[s.texel].astype(np.float64)
        facing = np.einsum("ij,ij->i", outward[surface.triangle[s.texel]], cam.centre - p)
        assert (facing > 0).all(), cam.name
    assert result.stats["orientation"]["pieces_turned"] == 1  # found inward and turned
