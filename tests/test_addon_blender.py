"""The add-on inside Blender (the bpy module, in this process): exact cameras, grouping, units, Z up,
points, mesh, broken inputs, the CLI and the reconstruct operator."""
from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_addon import cli  # noqa: E402
from blender_addon.blender import blend_files  # noqa: E402
from blender_addon.blender import cameras as bl_cameras  # noqa: E402
from blender_addon.blender.mesh_arrays import arrays_from_mesh  # noqa: E402
from blender_addon.blender.scene import import_reconstruction  # noqa: E402
from blender_addon.io.plan import ImportOptions  # noqa: E402
from tests.fixtures import addon_support  # noqa: E402

TOLERANCE_PX = 0.01
DATA = ("objects", "cameras", "meshes", "materials", "images", "node_groups", "collections")


addon = pytest.fixture(scope="module", autouse=True, name="addon")(addon_support.registered_addon)


@pytest.fixture(autouse=True)
def empty_scene():
    blend_files.clear_scene()
    yield


@pytest.fixture(scope="module")
def workspace():
    return addon_support.sample_workspace()


@pytest.fixture(scope="module")
def output():
    return addon_support.sample_output()


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    return addon_support.synthetic_model(tmp_path_factory.mktemp("models"))


def test_sample_cameras_project_like_pycolmap(workspace):
    import pycolmap

    result = import_reconstruction(bpy.context, workspace)
    assert sorted(c.name for c in result.cameras) == ["1A", "1B", "1C", "2A", "2B", "2C"]
    points = np.array([p.xyz for p in pycolmap.Reconstruction(str(workspace / "sparse")).points3D.values()])[::40]
    errors = addon_support.projection_errors(result, workspace / "sparse", points)
    assert max(errors.values()) <= TOLERANCE_PX, errors


@pytest.mark.parametrize("kind", ["bin", "txt"])
def test_awkward_cameras_project_like_pycolmap(models, kind):
    """fx != fy both ways, off-centre principal points, a portrait image, SIMPLE_PINHOLE; binary and 3.x text."""
    result = import_reconstruction(bpy.context, models[kind])
    assert sorted(c.name for c in result.cameras) == ["cam_a", "cam_b", "cam_c"]
    points = np.random.default_rng(1).uniform(-200, 200, (200, 3))
    errors = addon_support.projection_errors(result, models[kind], points)
    assert max(errors.values()) <= TOLERANCE_PX, errors
    aspects = {c.name: tuple(c.data[bl_cameras.PIXEL_ASPECT_KEY]) for c in result.cameras}
    assert aspects["cam_a"][1] == 1.0 and aspects["cam_a"][0] == pytest.approx(1800 / 1500)
    assert aspects["cam_b"][0] == 1.0 and aspects["cam_b"][1] == pytest.approx(1210 / 990)


def test_binary_and_text_models_give_the_same_cameras(models):
    matrices = {}
    for kind in ("bin", "txt"):
        blend_files.clear_scene()
        result = import_reconstruction(bpy.context, models[kind])
        matrices[kind] = {c.name: np.array(c.matrix_world) for c in result.cameras}
    for name, matrix in matrices["bin"].items():
        np.testing.assert_allclose(matrices["txt"][name], matrix, atol=1e-6)


def test_hierarchy_names_units_and_z_up(output, workspace):
    result = import_reconstruction(bpy.context, output)
    root = result.root
    frame = bpy.data.objects[f"{root.name} frame 000"]
    rig = bpy.data.objects[f"{frame.name} rig 1"]
    assert frame.parent == root and rig.parent == frame
    assert sorted(c.name for c in rig.children) == ["1A", "1B", "1C", "2A", "2B", "2C"]
    assert {o.parent for o in result.points + result.meshes} == {frame}
    assert {c["colmap_role"] for c in result.cameras} == {"stereo", "texture"}
    # Manifest up (the rig's, close to +y in the model) becomes +Z; cameras keep unit scale, meshes carry
    # the mm -> m scale.
    up = np.array(json.loads((output / "manifest.json").read_text())["up"])
    np.testing.assert_allclose(np.array(root.matrix_world)[:3, :3] @ (up / np.linalg.norm(up)), [0, 0, 1], atol=1e-6)
    for camera in result.cameras:
        np.testing.assert_allclose(np.array(camera.matrix_world.to_scale()), 1.0, atol=1e-6)
        assert camera.matrix_world.col[1].z > 0.9  # image up points up
    assert tuple(result.meshes[0].matrix_world.to_scale()) == pytest.approx((0.001,) * 3)
    # The rig is ~0.8 m from the head: metres after the default scale.
    distances = [np.linalg.norm(np.array(c.matrix_world.translation)) for c in result.cameras]
    assert 0.7 < np.median(distances) < 0.9

    # A bare workspace has no manifest 'up': it is derived from the cameras and lands within 1 degree.
    blend_files.clear_scene()
    derived = import_reconstruction(bpy.context, workspace)
    up = np.array(derived.root.matrix_world)[:3, :3].T @ [0, 0, 1]
    assert np.degrees(np.arccos(np.clip(up @ [0, 1, 0], -1, 1))) < 1.0

    blend_files.clear_scene()
    flat = import_reconstruction(bpy.context, output, ImportOptions(scale=1.0, z_up=False, points=False,
                                                                    mesh=False))
    np.testing.assert_allclose(np.array(flat.root.matrix_world), np.eye(4))
    assert not flat.points and not flat.meshes
    assert 700 < np.median([np.linalg.norm(np.array(c.matrix_world.translation)) for c in flat.cameras]) < 900


def test_mesh_and_points_keep_the_file_data(output):
    from colmap_bridge.meshio import read_mesh, read_ply

    result = import_reconstruction(bpy.context, output)
    vertices, faces = read_mesh(output / "frame_000" / "mesh.ply")
    got_vertices, got_faces = arrays_from_mesh(result.meshes[0].data)
    np.testing.assert_allclose(got_vertices, vertices, atol=1e-4)  # float32 in Blender, mm
    np.testing.assert_array_equal(got_faces, faces)

    cloud = result.points[0]
    fused = read_ply(output / "frame_000" / "fused.ply")["vertex"]
    assert len(cloud.data.vertices) == len(fused["x"])
    colours = np.empty(len(fused["x"]) * 4, np.float32)
    cloud.data.color_attributes["Col"].data.foreach_get("color", colours)
    srgb = np.stack([fused["red"], fused["green"], fused["blue"]], 1) / 255.0
    linear = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    np.testing.assert_allclose(colours.reshape(-1, 4)[:, :3], linear, atol=1e-5)
    # Geometry Nodes turn the mesh into a point cloud with the colour material: what Cycles renders.
    depsgraph = bpy.context.evaluated_depsgraph_get()
    assert cloud.evaluated_get(depsgraph).modifiers["Point display"].node_group.nodes.get("Mesh to Points")
    found = []
    for instance in depsgraph.object_instances:  # instances are only valid inside the loop
        if instance.object.original == cloud and instance.object.type == 'POINTCLOUD':
            pointcloud = instance.object.data
            radii = np.empty(len(pointcloud.points), np.float32)
            pointcloud.attributes["radius"].data.foreach_get("value", radii)
            found.append((len(pointcloud.points), pointcloud.materials[0].node_tree.nodes["Attribute"].attribute_name,
                          float(radii.min()), float(radii.max()), "Col" in pointcloud.attributes))
    assert found == [(len(fused["x"]), "Col", 0.5, 0.5, True)]


def test_cameras_get_backgrounds_and_optional_image_planes(workspace):
    result = import_reconstruction(bpy.context, workspace, ImportOptions(image_planes=True))
    for camera in result.cameras:
        background = camera.data.background_images[0]
        assert Path(background.image.filepath) == workspace / "images" / camera["colmap_image"]
        plane = next(c for c in camera.children if c.type == 'MESH')
        # The plane fills the view exactly: its corners project onto the image corners.
        from bpy_extras.object_utils import world_to_camera_view

        scene = bpy.context.scene
        bl_cameras.apply_render_settings(scene, camera)
        corners = [world_to_camera_view(scene, camera, plane.matrix_world @ v.co) for v in plane.data.vertices]
        np.testing.assert_allclose(sorted((round(c.x, 4), round(c.y, 4)) for c in corners),
                                   [(0, 0), (0, 1), (1, 0), (1, 1)], atol=1e-4)


def test_render_size_follows_the_scene_camera(models):
    result = import_reconstruction(bpy.context, models["bin"])
    scene = bpy.context.scene
    by_name = {c.name: c for c in result.cameras}
    scene.camera = by_name["cam_b"]
    bl_cameras._follow_scene_camera(scene)  # what the depsgraph handler runs
    assert (scene.render.resolution_x, scene.render.resolution_y) == (640, 960)
    assert scene.render.pixel_aspect_y == pytest.approx(1210 / 990, rel=1e-6)
    bpy.ops.object.select_all(action='DESELECT')
    bpy.context.view_layer.objects.active = by_name["cam_c"]
    assert bpy.ops.colmap_bridge.use_camera() == {'FINISHED'}
    assert scene.camera == by_name["cam_c"]
    assert (scene.render.resolution_x, scene.render.resolution_y, scene.render.pixel_aspect_y) == (1280, 720, 1.0)


def _snapshot():
    scene = bpy.context.scene
    state = {name: sorted(b.name for b in getattr(bpy.data, name)) for name in DATA}
    state["scene"] = (scene.camera and scene.camera.name, scene.render.resolution_x, scene.render.resolution_y)
    return state


def _break(kind: str, tmp: Path, workspace: Path, output: Path) -> tuple[Path, str]:
    """A broken copy of an input and the file its error must name."""
    ws = tmp / "ws"
    shutil.copytree(workspace, ws, ignore=shutil.ignore_patterns("images", "distorted", "stereo"))
    sparse = ws / "sparse"
    if kind == "missing_images_bin":
        (sparse / "images.bin").unlink()
        return ws, "images.bin"
    if kind == "truncated_images_bin":
        data = (sparse / "images.bin").read_bytes()
        (sparse / "images.bin").write_bytes(data[: len(data) // 2])
        return ws, "images.bin"
    if kind == "truncated_cameras_bin":
        (sparse / "cameras.bin").write_bytes((sparse / "cameras.bin").read_bytes()[:50])
        return ws, "cameras.bin"
    if kind == "truncated_points_bin":
        data = (sparse / "points3D.bin").read_bytes()
        (sparse / "points3D.bin").write_bytes(data[:1000])
        return ws, "points3D.bin"
    if kind == "missing_frames_bin":
        (sparse / "frames.bin").unlink()
        return ws, "frames.bin"
    if kind == "unknown_camera_txt":
        import pycolmap

        text = tmp / "txt"
        text.mkdir()
        pycolmap.Reconstruction(str(sparse)).write_text(str(text))
        for name in ("rigs.txt", "frames.txt"):
            (text / name).unlink()
        lines = (text / "images.txt").read_text().splitlines()
        first = next(i for i, line in enumerate(lines) if line and not line.startswith("#"))
        fields = lines[first].split()
        fields[8] = "99"
        lines[first] = " ".join(fields)
        (text / "images.txt").write_text("\n".join(lines) + "\n")
        return text, "images.txt"
    out = tmp / "out"
    shutil.copytree(output, out, ignore=shutil.ignore_patterns("images", "distorted", "stereo"))
    manifest = (out / "manifest.json").read_text()
    if kind == "manifest_without_frames":
        import json

        data = json.loads(manifest)
        del data["frames"]
        (out / "manifest.json").write_text(json.dumps(data))
        return out, "manifest.json"
    if kind == "manifest_missing_mesh":
        (out / "frame_000" / "mesh.ply").unlink()
        return out, "manifest.json"
    if kind == "truncated_mesh_ply":
        path = out / "frame_000" / "mesh.ply"
        path.write_bytes(path.read_bytes()[:200000])
        return out, "mesh.ply"
    raise ValueError(kind)


BROKEN = ["missing_images_bin", "truncated_images_bin", "truncated_cameras_bin", "truncated_points_bin",
          "missing_frames_bin", "unknown_camera_txt", "manifest_without_frames", "manifest_missing_mesh",
          "truncated_mesh_ply"]


@pytest.mark.parametrize("kind", BROKEN)
def test_broken_input_is_reported_and_changes_nothing(kind, tmp_path, workspace, output, capsys):
    source, culprit = _break(kind, tmp_path, workspace, output)
    import_reconstruction(bpy.context, addon_support.synthetic_model(tmp_path / "ok")["bin"])  # something to keep
    before = _snapshot()
    with pytest.raises(RuntimeError) as raised:  # bpy turns an operator's ERROR report into RuntimeError
        bpy.ops.colmap_bridge.import_reconstruction(directory=str(source))
    assert culprit in str(raised.value) and "expected" in str(raised.value)
    assert _snapshot() == before

    blend = tmp_path / "scene.blend"
    assert cli.main(["import", str(source), "-o", str(blend)]) == 2
    err = capsys.readouterr().err
    assert culprit in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not blend.exists()
    assert _snapshot() == before


def test_cli_import_saves_a_blend(tmp_path, output):
    blend = tmp_path / "scene.blend"
    assert cli.main(["import", str(output), "-o", str(blend), "--no-points"]) == 0
    with bpy.data.libraries.load(str(blend)) as (source, _):
        names = set(source.objects)
    assert {"1A", "1B", "1C", "2A", "2B", "2C"} <= names
    assert not [p for p in tmp_path.iterdir() if p.name != "scene.blend"]  # no temporary file left
    assert cli.main(["--help"]) == 0
    assert set(cli.SUBCOMMANDS) >= {"import"}


FAKE_BRIDGE = """
import sys, time
print("reconstruct", sys.argv[1:], flush=True)
for i in range(1, 6):
    sys.stdout.write(f"\\rpipeline: {i * 20}%|#####| {i}/5 [00:00<00:00]")
    sys.stdout.flush()
    time.sleep(0.05)
print("\\ndone", flush=True)
"""


def test_reconstruct_operator_runs_the_bridge_and_imports(tmp_path, output):
    fake = tmp_path / "fake_bridge.py"
    fake.write_text(FAKE_BRIDGE)
    capture = tmp_path / "capture"
    capture.mkdir()
    result = bpy.ops.colmap_bridge.reconstruct(capture=str(capture), output=str(output),
                                               bridge_executable=f"{sys.executable} {fake}", points=False)
    assert result == {'FINISHED'}
    settings = bpy.context.scene.colmap_bridge
    assert settings.progress == pytest.approx(1.0) and settings.status == "done" and not settings.running
    assert {"1A", "2C"} <= {o.name for o in bpy.data.objects if o.type == 'CAMERA'}

    # a sequence through batch: its arguments, and exit 3 (some frames failed) still imports the others
    batch = tmp_path / "fake_batch.py"
    batch.write_text(f"import sys\nopen({str(tmp_path / 'argv.txt')!r}, 'w').write(' '.join(sys.argv[1:]))\n"
                     "print('batch: 100%|##| 4/4 [00:01<00:00, done 3, failed 1, running 0]')\nsys.exit(3)\n")
    settings.use_batch, settings.workers = True, 2
    try:
        result = bpy.ops.colmap_bridge.reconstruct(capture=str(capture), output=str(output),
                                                   bridge_executable=f"{sys.executable} {batch}", points=False)
    finally:
        settings.use_batch = False
    assert result == {'FINISHED'} and settings.progress == pytest.approx(1.0)
    assert (tmp_path / "argv.txt").read_text() == f"batch {capture} -o {output} --workers 2"

    failing = tmp_path / "failing.py"
    failing.write_text("import sys\nprint('bad capture: no calibration')\nsys.exit(2)\n")
    with pytest.raises(RuntimeError, match="exited with 2.*bad capture"):
        bpy.ops.colmap_bridge.reconstruct(capture=str(capture), output=str(tmp_path / "o"),
                                          bridge_executable=f"{sys.executable} {failing}")


def test_operator_defaults_are_the_options_dataclasses_defaults():
    """The operators read their defaults from the dataclasses the CLI reads (no restated literals)."""
    from blender_addon.geometry import CleanupOptions, HoleOptions
    from blender_addon.options import BakeSettings, ExportSettings, SmoothSettings

    def defaults(idname):
        group, name = idname.split(".")
        props = getattr(getattr(bpy.ops, group), name).get_rna_type().properties
        return {p.identifier: p.default for p in props if hasattr(p, "default") and not getattr(p, "is_array", False)}

    imported, options = defaults("colmap_bridge.import_reconstruction"), ImportOptions()
    assert imported["scale"] == pytest.approx(options.scale)
    assert imported["point_radius"] == pytest.approx(options.point_radius)
    assert (imported["z_up"], imported["points"], imported["image_planes"]) == (options.z_up, options.points,
                                                                                options.image_planes)
    clean, cleanup = defaults("colmap_bridge.clean_mesh"), CleanupOptions()
    assert clean["merge_distance"] == pytest.approx(cleanup.merge_distance_mm)
    assert clean["min_island_faces"] == cleanup.min_island_faces
    fill, holes = defaults("colmap_bridge.fill_holes"), HoleOptions()
    assert fill["max_diameter"] == pytest.approx(holes.max_diameter_mm) and fill["max_edges"] == holes.max_edges
    assert (fill["outer_border"], int(fill["fairing_order"])) == (holes.outer_border, holes.fairing_order)
    assert int(defaults("colmap_bridge.smooth")["preset"]) == SmoothSettings().preset
    bake, settings = defaults("colmap_bridge.bake_texture"), BakeSettings()
    assert {k: bake[k] for k in ("resolution", "padding", "atlas", "texture_format", "quality")} == {
        "resolution": settings.resolution, "padding": settings.padding, "atlas": settings.atlas,
        "texture_format": settings.texture_format, "quality": settings.quality}
    export, chosen = defaults("colmap_bridge.export"), ExportSettings()
    assert {f for f in ("obj", "ply", "glb", "gltf") if export[f"{f}_format"]} == set(chosen.formats)
    assert (export["units"], export["up_axis"], export["exr"]) == (chosen.units, chosen.up_axis, "exr" in chosen.textures)
