"""Bake quality against the true albedo (issue 20), reduced. benchmarks/bench_texture_quality.py has
the full-size figures and the targets.

- the stand-in: half-size undistorted cameras photographing the detailed albedo directly, features
  twice the sample's size, a 2048^2 atlas (the sample's 4096^2 texel-to-pixel ratio);
- the real chain: a capture of the sample's subject and rig generated at quarter size with the
  detailed albedo (features x4), its raw distorted colour images through the bridge's import into
  the bake (1024^2 atlas), scored against the capture's own ground truth.
"""
from __future__ import annotations

import json

import pytest

from blender_addon.texturing.bake import SOURCE_FILLED, BakeOptions
from tests.fixtures.texture_quality import capture_scene, standin_scene


@pytest.fixture(scope="module")
def scene():
    return standin_scene(camera_scale=0.5, detail=2.0, resolution=2048)


@pytest.fixture(scope="module")
def figures(scene):
    out = {}
    for interpolation in ("cubic", "linear"):
        result = scene.bake(BakeOptions(interpolation=interpolation))
        out[interpolation] = scene.score(result)
        out[interpolation + "_result"] = result
    print(json.dumps({k: v for k, v in out.items() if not k.endswith("_result")}, indent=1))
    return out


def test_bake_is_close_to_the_true_albedo_where_cameras_see_it(figures):
    got = figures["cubic"]
    ceiling = min(got["psnr_photo_vs_truth"].values())  # the photos' own PSNR against the truth
    # measured: 41.6 dB over the texels seen within 60 deg, 39.6 dB where one camera sees, against
    # photos that are themselves 43.0 dB from the truth (their pixels' blur and noise)
    assert got["psnr_seen_60"] >= ceiling - 1.8, got
    assert got["psnr_one_camera"] >= 38.5, got
    # rendered into the cameras (42.2 and 44.0 dB measured)
    assert got["in_camera_pixels"]["psnr_seen_60"] >= 41.5, got
    assert got["in_camera_pixels"]["psnr_one_camera"] >= 42.0, got


def test_bake_keeps_the_photos_detail(figures):
    cubic, linear = figures["cubic"], figures["linear"]
    assert min(cubic["sharpness"].values()) >= 0.88, cubic["sharpness"]
    # bilinear look-ups blur half a pixel on average: what the cubic ones win back
    assert min(cubic["sharpness"].values()) >= min(linear["sharpness"].values()) + 0.05
    assert cubic["psnr_seen_60"] >= linear["psnr_seen_60"] + 0.5


def test_surface_no_camera_sees_is_filled_and_marked(scene, figures):
    result, truth = figures["cubic_result"], scene.truth
    source = result.source.ravel()[scene.surface.pixel]
    # what the cameras truly cannot see got no photo's colour (grazing texels at silhouettes aside)
    assert figures["cubic"]["unseen_not_marked"] <= 0.02
    assert (source[truth.unseen] == SOURCE_FILLED).mean() >= 0.98
    # and what one camera sees well is coloured by it
    well = truth.seen & (truth.cos > 0.5)
    for k in range(len(scene.cameras)):
        only = well[k] & (truth.seen.sum(axis=0) == 1)
        assert (source[only] == k + 1).mean() >= 0.98


@pytest.fixture(scope="module")
def capture_figures(tmp_path_factory):
    from samples.matrix import ensure_variant

    root = tmp_path_factory.mktemp("texture-capture")
    capture = ensure_variant("sample", 0.25, root / "matrix", albedo="detailed")
    scene = capture_scene(capture, 1024, root / "cache")
    got = scene.score(scene.bake())
    print(json.dumps(got, indent=1))
    return got


def test_bake_of_a_generated_capture_through_the_import_meets_the_targets(capture_figures):
    got = capture_figures
    # measured at this size: 42.02 dB within 60 deg, 39.57 dB where one camera sees (targets 42 and
    # 38); in the cameras' pixels 42.35 / 44.87 dB. With COLMAP's own texture images (bilinear,
    # half-pixel principal-point shifts) the half-size capture gave 40.40 dB within 60 deg; with
    # Lanczos on COLMAP's cameras 41.54 dB at this size
    assert got["psnr_seen_60"] >= 41.7, got
    assert got["psnr_one_camera"] >= 39.0, got
    assert got["in_camera_pixels"]["psnr_seen_60"] >= 41.9, got
    # the undistorted photos themselves: 43.07 / 42.91 dB (COLMAP's: 1C 39.0, 2C 40.5 at half size)
    assert min(got["psnr_photo_vs_truth"].values()) >= 42.5, got
    # the bake stays within 1.3 dB of the better photo (measured 1.05: one more resampling, two blended)
    assert got["psnr_seen_60"] >= max(got["psnr_photo_vs_truth"].values()) - 1.3, got
    # measured 0.924 / 0.921 (bilinear photo look-ups: 0.84 / 0.81 with Lanczos-only photos)
    assert min(got["sharpness"].values()) >= 0.9, got["sharpness"]
    # surface no camera truly sees that still took a photo's colour: grazing texels just inside the
    # silhouettes, wider in pixels at this size (measured 3.1 %; 1.1 % at half size)
    assert got["unseen_not_marked"] <= 0.04


@pytest.fixture(scope="module")
def smooth_scene():
    """The sample's mesh and quarter-size texture cameras photographing a smooth albedo (no detail
    finer than ~20 mm) with 3 DN of noise: the bake's error against the truth is the noise."""
    from dataclasses import replace

    import numpy as np

    from blender_addon.texturing.atlas import rasterize_atlas
    from tests.fixtures.texture_quality import render_photo, scaled_camera, true_visibility
    from tests.fixtures.texture_scene import face_atlas, face_mesh, texture_cameras

    v, f = face_mesh()
    cams = [scaled_camera(c, 0.25) for c in texture_cameras()[0]]

    def albedo(points, triangles=None, bary=None):
        p = np.asarray(points, dtype=np.float64)
        wave = 0.5 + 0.5 * np.sin(p[:, 0] / 23.0) * np.cos(p[:, 1] / 31.0)
        return np.stack([0.30 + 0.15 * wave, 0.20 + 0.08 * wave, 0.15 + 0.05 * wave], axis=1)

    photos = [render_photo(c, v, f, albedo, supersample=2, noise_dn=3.0, seed=10 + k) for k, c in enumerate(cams)]
    atlas = replace(face_atlas(), resolution=512)
    surface = rasterize_atlas(atlas, v, f)
    truth = true_visibility(cams, v, f, surface.position, surface.triangle)
    return v, f, cams, photos, surface, albedo(surface.position), truth


def test_cameras_that_see_a_point_well_average_their_noise(smooth_scene):
    """Where both texture cameras see the surface within 60 deg, the blend of the two is closer to
    the truth than either camera baked alone: their noise is independent and averages (two equal
    weights halve its variance, -3 dB)."""
    import numpy as np

    from blender_addon.texturing.bake import bake

    v, f, cams, photos, surface, truth_colour, truth = smooth_scene
    both = (truth.seen & (truth.cos >= 0.5)).all(axis=0)
    assert both.sum() > 5000

    def mse(cameras, pics, options=BakeOptions()):
        image = bake(v, f, surface, cameras, pics, options).image.reshape(-1, 3)[surface.pixel]
        from blender_addon.texturing.image import linear_to_srgb

        return float(np.mean((linear_to_srgb(image[both]).astype(np.float64) - linear_to_srgb(truth_colour[both])) ** 2))

    pair = mse(cams, photos)
    alone = [mse([c], [p]) for c, p in zip(cams, photos)]
    print(f"MSE over texels both see within 60 deg: blend {pair:.3g}, 1C alone {alone[0]:.3g}, 2C alone {alone[1]:.3g};"
          f" gain {10 * np.log10(min(alone) / pair):.2f} dB")
    # measured: gain 2.8 dB over the better camera (3 dB is the ideal for two equal weights)
    assert pair <= 0.6 * min(alone)
    # the angle and distance terms weigh only where there is detail above the noise: fixed
    # cos^3 / z^2 weights favour one camera where both see well
    fixed = mse(cams, photos, BakeOptions(adaptive_weights=False))
    print(f"fixed weights: {fixed:.3g} ({10 * np.log10(min(alone) / fixed):.2f} dB)")
    assert pair <= 0.9 * fixed, (pair, fixed)
    # the photos' pixel-blur correction stays off where there is no detail above the noise
    uncorrected = mse(cams, photos, BakeOptions(pixel_aperture=0.0))
    assert pair <= 1.05 * uncorrected, (pair, uncorrected)
