"""The baked model rendered by Cycles (emission, Standard view transform) from each texture
camera reproduces that camera's undistorted photo."""
from __future__ import annotations

import numpy as np
import pytest

from blender_addon.texturing.image import erode_distance

from .fixtures.texture_scene import bridge_camera, face_bake, face_mesh

bpy = pytest.importorskip("bpy")


def _scene():
    import addon_utils

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("cycles", default_set=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = 16
    sc.cycles.use_denoising = False
    sc.cycles.use_adaptive_sampling = False
    sc.cycles.max_bounces = 0
    sc.render.resolution_percentage = 100
    sc.render.dither_intensity = 0.0  # 8-bit output without added noise
    sc.render.image_settings.file_format = "PNG"
    sc.render.image_settings.color_mode = "RGB"
    sc.render.image_settings.color_depth = "8"
    sc.display_settings.display_device = "sRGB"
    sc.view_settings.view_transform = "Standard"  # no tone mapping: emission colour = pixel colour
    sc.view_settings.look = "None"
    sc.view_settings.exposure = 0.0
    sc.view_settings.gamma = 1.0
    sc.world = None
    return sc


def _blender_camera(cam):
    """A Blender camera equal to the PINHOLE camera (K, R, t), placed by the sample generator's own
    function (lens from fx, shift from the principal point over max(w, h), CV -> Blender axes by a
    half turn about x). fy differs from fx by ~1e-4 here: ignored, < 0.1 px at the border."""
    from samples.generator.cycles import place_camera

    return place_camera(bridge_camera(cam), cam.K[0, 0], cam.K[0, 2], cam.K[1, 2], cam.width, cam.height)


def test_cycles_render_of_the_baked_model_matches_each_photo(tmp_path):
    import cv2
    from colmap_bridge.evaluate.raster import rasterize

    from blender_addon.blender.images import load_image
    from blender_addon.blender.meshes import textured_object
    from blender_addon.export.images import write_texture
    from blender_addon.texturing.quality import psnr

    v, f = face_mesh()
    atlas, surface, cams, photos, result = face_bake()
    png = write_texture(tmp_path / "albedo.png", result.image)
    _scene()
    textured_object("face", v[atlas.vertex_map], atlas.faces, atlas.corner_uv, load_image(png))
    scores = {}
    for cam, photo in zip(cams, photos):
        _blender_camera(cam)
        out = tmp_path / f"render_{cam.name}.png"
        bpy.context.scene.render.filepath = str(out)
        bpy.ops.render.render(write_still=True)
        render = cv2.imread(str(out), cv2.IMREAD_COLOR)[..., ::-1]
        assert render.shape == photo.shape
        _, ids = rasterize(bridge_camera(cam), v, f)
        # inside the subject, away from its outline (where the photo mixes in the background)
        mask = erode_distance(ids >= 0, 3) >= 3
        scores[cam.name] = psnr(render / 255.0, photo / 255.0, mask)
        outside = erode_distance(ids < 0, 3) >= 3
        assert render[outside].max() == 0  # nothing rendered where there is no subject
    print("Cycles re-projection PSNR (sRGB, dB):", {k: round(s, 2) for k, s in scores.items()})
    assert all(s >= 30.0 for s in scores.values()), scores


def test_corner_uvs_survive_a_round_trip_through_a_blender_mesh():
    from blender_addon.blender.mesh_arrays import arrays_from_mesh, corner_uv_from_mesh, mesh_from_arrays

    rng = np.random.default_rng(0)
    v = rng.random((6, 3))
    f = np.array([[0, 1, 2], [2, 3, 0], [3, 4, 5]])
    uv = rng.random((9, 2)).astype(np.float32)
    mesh = mesh_from_arrays("uv", v, f, corner_uv=uv)
    v2, f2 = arrays_from_mesh(mesh)
    assert np.array_equal(f2, f) and np.allclose(v2, v, atol=1e-6)
    assert np.allclose(corner_uv_from_mesh(mesh), uv)
    # a quad is fanned into two triangles with matching UVs
    import bmesh

    bm = bmesh.new()
    verts = [bm.verts.new(p) for p in ((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0))]
    bm.faces.new(verts)
    quad = bpy.data.meshes.new("quad")
    bm.to_mesh(quad)
    bm.free()
    layer = quad.uv_layers.new(name="UVMap")
    layer.data.foreach_set("uv", np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32).ravel())
    _, tris = arrays_from_mesh(quad)
    cuv = corner_uv_from_mesh(quad)
    pos = np.array([[0, 0], [1, 0], [1, 1], [0, 1]])[tris.ravel()]
    assert tris.shape == (2, 3) and np.allclose(cuv, pos)
    assert corner_uv_from_mesh(bpy.data.meshes.new("none")) is None


def test_blender_smart_uv_atlas_bakes_as_well_as_xatlas():
    from blender_addon.blender.uv import smart_uv_atlas
    from blender_addon.texturing import AtlasOptions, bake, rasterize_atlas
    from blender_addon.texturing.image import linear_to_srgb
    from blender_addon.texturing.quality import psnr, render_atlas, seam_scores
    from blender_addon.texturing.raster import fragments

    from .fixtures.texture_scene import texture_cameras

    v, f = face_mesh()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    atlas = smart_uv_atlas(v, f, AtlasOptions(resolution=512, padding=2))
    assert atlas.faces.shape == f.shape and np.array_equal(atlas.vertex_map[atlas.faces], f)
    assert atlas.uv.min() >= 0 and atlas.uv.max() <= 1
    claims = np.concatenate([fr.pixel for fr in fragments(atlas.texel_xy(), atlas.faces, 512, 512)])
    assert (np.unique(claims, return_counts=True)[1] > 1).mean() < 0.05  # charts do not overlap
    cams, photos = texture_cameras()
    result = bake(v, f, rasterize_atlas(atlas, v, f), cams, photos)
    for cam, photo in zip(cams, photos):
        render, covered = render_atlas(cam, v, f, atlas, result.image)
        mask = erode_distance(covered, 3) >= 3
        assert psnr(linear_to_srgb(render), photo / 255.0, mask) > 38
    s = seam_scores(atlas, linear_to_srgb(result.image))
    assert s["seam_mean"] <= s["interior_mean"]
