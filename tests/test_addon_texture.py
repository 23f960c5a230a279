"""Bake Texture and Export operators inside Blender (bpy module, this process) on the sample
imported as an artist would: the bridge output folder with the ground-truth mesh as mesh.ply,
under the importer's Z-up root at scale 0.001."""
from __future__ import annotations

import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_addon import panels  # noqa: E402
from blender_addon.blender import blend_files  # noqa: E402
from blender_addon.blender import texture_steps  # noqa: E402
from blender_addon.blender.scene import import_reconstruction  # noqa: E402
from blender_addon.export.transform import ExportTransform  # noqa: E402
from blender_addon.io.plan import ImportOptions  # noqa: E402
from blender_addon.texturing import Cancelled, load_cameras, read_photo  # noqa: E402
from blender_addon.texturing.image import erode_distance, linear_to_srgb  # noqa: E402
from blender_addon.texturing.quality import psnr, render_atlas  # noqa: E402
from colmap_bridge.meshio import read_mesh  # noqa: E402
from tests.fixtures import addon_support  # noqa: E402

addon = pytest.fixture(scope="module", autouse=True, name="addon")(addon_support.registered_addon)


@pytest.fixture(scope="module")
def output():
    return addon_support.sample_output()


@pytest.fixture(scope="module")
def truth(output):
    return read_mesh(output / "frame_000" / "mesh.ply")


def imported(output):
    blend_files.clear_scene()
    result = import_reconstruction(bpy.context, output, ImportOptions(points=False, background_images=False))
    mesh = result.meshes[0]
    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj is mesh)
    bpy.context.view_layer.objects.active = mesh
    return mesh


@pytest.fixture(scope="module")
def baked(output):
    """The sample baked once by the operator at 512^2 (PNG packed)."""
    mesh = imported(output)
    assert bpy.ops.colmap_bridge.bake_texture(resolution=512, padding=2) == {'FINISHED'}
    return mesh


def test_the_bake_and_export_rows_become_buttons():
    assert {"colmap_bridge.bake_texture", "colmap_bridge.export"} <= {i for i, _ in panels.LATER_STEPS}
    assert panels.operator_available("colmap_bridge.bake_texture")
    assert panels.operator_available("colmap_bridge.export")


def test_the_capture_is_found_and_the_mesh_is_in_workspace_millimetres(output, truth):
    mesh = imported(output)
    capture = texture_steps.capture_of(mesh)
    assert capture.workspace == output / "frame_000" / "workspace" and capture.frame == "000"
    up = json.loads((output / "manifest.json").read_text())["up"]  # the bridge's rig up, close to +y
    assert capture.roles["1C"] == "texture" and capture.up == pytest.approx(tuple(up))
    vertices, faces = texture_steps.model_arrays(mesh, capture)
    # through the importer's Z-up turn and 0.001 scale and back: the bridge's world mm
    assert np.abs(vertices - truth[0]).max() < 1e-3 and np.array_equal(faces, truth[1])
    assert not bpy.ops.colmap_bridge.export.poll()  # nothing baked yet


def test_bake_operator_textures_the_mesh_as_the_photos_show_it(baked, output, truth):
    report = json.loads(baked[texture_steps.BAKE_PROPERTY])
    assert report["cameras"] == ["1C", "2C"] and report["atlas_method"] == "smart"
    assert texture_steps.BAKE_PROPERTY + ".json" in bpy.data.texts
    layer = baked.data.uv_layers.active
    assert layer.name == texture_steps.UV_LAYER
    image = next(n.image for n in baked.active_material.node_tree.nodes if n.type == 'TEX_IMAGE')
    assert tuple(image.size) == (512, 512) and image.packed_file is not None
    # the float bake and the source map travel in the .blend beside the 8-bit texture
    linear = bpy.data.images[report["images"]["linear"]]
    assert linear.is_float and linear.packed_file is not None and tuple(linear.size) == (512, 512)
    source_image = bpy.data.images[report["images"]["source"]]
    assert source_image.colorspace_settings.name == "Non-Color" and source_image.packed_file is not None
    assert report["quality"]["source_map"]["legend"]["2"] == "2C"
    # independent check: the texture read back from Blender, re-projected into each camera
    read_back = texture_steps.baked_texture(baked)
    atlas, texture = read_back.atlas, read_back.linear
    assert set(np.unique(read_back.source)) <= {0, 1, 2, 255} and (read_back.source == 255).any()
    png = texture_steps._pixels(image)[..., :3]
    assert np.abs(linear_to_srgb(texture) - png).max() <= 1 / 255  # the PNG: the float bake's rendition (half float)
    assert len(np.unique(texture[..., 0])) > 1000  # and the float bake is not the PNG decoded
    v, f = truth
    cams = load_cameras(output / "frame_000" / "workspace", role="texture")
    for cam in cams:
        render, covered = render_atlas(cam, v, f, atlas, texture)
        mask = erode_distance(covered, 3) >= 3
        value = psnr(linear_to_srgb(render), read_photo(cam) / 255.0, mask)
        assert value >= 35.0, (cam.name, value)
        assert report["quality"]["psnr_db"][cam.name] == pytest.approx(value, abs=1.0)
    assert bpy.ops.colmap_bridge.export.poll()


def test_export_operator_writes_the_deliverable_in_the_chosen_units_and_axes(baked, output, truth, tmp_path):
    from plyfile import PlyData

    out = tmp_path / "deliverable"
    assert bpy.ops.colmap_bridge.export(directory=str(out), units='mm', up_axis='Z', exr=False,
                                        gltf_format=False) == {'FINISHED'}
    files = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    name = bpy.path.clean_name(baked.name)
    for expected in (f"models/{name}.obj", f"models/{name}.mtl", f"models/{name}.ply", f"models/{name}.glb",
                     f"textures/{name}_albedo.png", "metadata/quality.json", "metadata/calibration.json",
                     "metadata/parameters.json", "logs/process.log"):
        assert expected in files, files
    assert not any(p.endswith(".exr") or p.endswith(".gltf") for p in files)
    ply = PlyData.read(str(out / "models" / f"{name}.ply"))
    xyz = np.stack([ply["vertex"][k] for k in "xyz"], axis=1)
    up = np.asarray(json.loads((output / "manifest.json").read_text())["up"], float)  # the rig's up becomes +Z
    export = json.loads((out / "metadata" / "parameters.json").read_text())["export"]
    matrix = np.asarray(export["file_from_world"])
    expected = (matrix @ np.c_[truth[0], np.ones(len(truth[0]))].T).T[:, :3]
    assert len(xyz) == len(truth[0]) and np.abs(xyz - expected).max() < 1e-2
    assert export["up_axis"] == "Z" and np.allclose(matrix[:3, :3] @ (up / np.linalg.norm(up)), [0, 0, 1])
    # the face looks towards the cameras: in a Z-up file that is -Y (Blender's front view)
    cams = load_cameras(output / "frame_000" / "workspace", role=None)
    towards = np.mean([c.centre for c in cams], axis=0) - truth[0].mean(axis=0)
    assert (matrix[:3, :3] @ (towards / np.linalg.norm(towards)))[1] < -0.9


def test_exr_bake_keeps_float_texture_and_a_cancelled_bake_changes_nothing(output):
    mesh = imported(output)
    with pytest.raises(Cancelled):
        texture_steps.BakeJob(mesh, texture_steps.BakeSettings(resolution=128, padding=1)).run(
            lambda fraction, stage: not stage.startswith("sample"))
    job = texture_steps.BakeJob(mesh, texture_steps.BakeSettings(resolution=128, padding=1))
    job.cancel()
    job.start()
    while not job.finished():
        pass
    assert job.cancelled and job.result is None
    assert texture_steps.BAKE_PROPERTY not in mesh and texture_steps.UV_LAYER not in mesh.data.uv_layers
    assert bpy.ops.colmap_bridge.bake_texture(resolution=256, padding=2, texture_format='exr',
                                              quality=False) == {'FINISHED'}
    image = next(n.image for n in mesh.active_material.node_tree.nodes if n.type == 'TEX_IMAGE')
    assert image.is_float and tuple(image.size) == (256, 256)
    texture = texture_steps.baked_texture(mesh).linear
    assert texture.dtype == np.float32 and 0.02 < float(texture.mean()) < 0.8


def test_bake_on_a_mesh_that_was_not_imported_says_why(output):
    from blender_addon.blender.mesh_arrays import mesh_from_arrays

    blend_files.clear_scene()
    obj = bpy.data.objects.new("loose", mesh_from_arrays("loose", np.eye(3), np.array([[0, 1, 2]])))
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    with pytest.raises(RuntimeError, match="not imported by colmap-bridge"):
        bpy.ops.colmap_bridge.bake_texture(resolution=64)
    assert texture_steps.BAKE_PROPERTY not in obj


def _same_deliverable(a, b) -> None:
    """Same files with the same bytes, apart from the timings in the log and the quality report."""
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())

    def untimed(doc):
        if isinstance(doc, dict):
            return {k: untimed(v) for k, v in doc.items() if k not in ("seconds", "cpu_seconds")}
        return [untimed(v) for v in doc] if isinstance(doc, list) else doc

    for rel in files:
        if rel.suffix == ".json":
            assert untimed(json.loads((a / rel).read_text())) == untimed(json.loads((b / rel).read_text())), rel
        elif rel.suffix != ".log":
            assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel


SMALL = {"resolution": 64, "padding": 1}  # process runs at a texture size that keeps the tests quick


@pytest.fixture(scope="module")
def processed(output, tmp_path_factory):
    """The deliverable of ``process`` (the function) at SMALL, OBJ and PLY, PNG only."""
    from blender_addon.blender.process import process
    from blender_addon.options import BakeSettings, ExportSettings, ProcessOptions

    blend_files.clear_scene()
    options = ProcessOptions(bake=BakeSettings(**SMALL), export=ExportSettings(formats=("obj", "ply"), textures=("png",)))
    out = tmp_path_factory.mktemp("process") / "function"
    result = process(bpy.context, output, out, options)
    assert result.deliverables == {"000": out} and not bpy.data.objects
    return out, options


def _scene():
    return {kind: sorted(block.name for block in getattr(bpy.data, kind))
            for kind in ("objects", "meshes", "cameras", "materials", "images", "collections")}


def test_process_operator_gives_the_functions_deliverable_and_leaves_the_scene_alone(output, processed, tmp_path):
    from blender_addon.blender.process import process

    reference, options = processed
    assert panels.operator_available("colmap_bridge.process")
    blend_files.clear_scene()
    bpy.context.scene.collection.objects.link(bpy.data.objects.new("mine", None))
    before = _scene()
    assert bpy.ops.colmap_bridge.process(source=str(output), directory=str(tmp_path / "operator"), glb_format=False,
                                         gltf_format=False, exr=False, **SMALL) == {'FINISHED'}
    assert _scene() == before and bpy.context.scene.camera is None
    assert "1C" in (tmp_path / "operator" / "metadata" / "calibration.json").read_text()
    _same_deliverable(tmp_path / "operator", reference)
    # a cancel during the bake writes nothing and leaves the scene as it was
    with pytest.raises(Cancelled):
        process(bpy.context, output, tmp_path / "cancelled", options, progress=lambda fraction, stage: "bake" not in stage)
    assert _scene() == before and sorted(p.name for p in tmp_path.iterdir()) == ["operator"]
    with pytest.raises(RuntimeError, match="field 'Frames': no frame '007'"):
        bpy.ops.colmap_bridge.process(source=str(output), directory=str(tmp_path / "x"), frames="007")


class _Window:
    """What a modal operator's handler needs of Blender's window manager, around the real one
    (background Blender has no window to add a modal handler to); events come from the test."""

    def __init__(self):
        self.timers, self.handlers = [], []

    def __getattr__(self, name):
        return getattr(bpy.context.window_manager, name)

    def event_timer_add(self, step, window=None):
        self.timers.append(step)
        return step

    def event_timer_remove(self, timer):
        self.timers.remove(timer)

    def modal_handler_add(self, operator):
        self.handlers.append(operator)


class _Context:
    def __init__(self):
        self.window_manager, self.window = _Window(), object()

    def __getattr__(self, name):
        return getattr(bpy.context, name)


def _modal(operator, context, cancel_during: type | None = None) -> set[str]:
    """Drive ``operator`` as Blender's event loop would: timer events until it ends (Esc as soon as
    a job of type ``cancel_during`` runs)."""
    import time
    from types import SimpleNamespace

    state = operator._next_stage(context)
    while state == {'RUNNING_MODAL'}:
        time.sleep(0.05)
        job = operator._stage.job
        if cancel_during is not None and isinstance(job, cancel_during):
            operator.modal(context, SimpleNamespace(type='ESC'))
        state = operator.modal(context, SimpleNamespace(type='TIMER'))
    return state


def test_process_operator_modal_runs_the_jobs_in_threads_and_esc_writes_nothing(output, processed, tmp_path):
    """The modal path of ThreadedStep (Process): jobs in threads, Blender work between them in the
    main thread; the same deliverable as the blocking call; Esc during the bake writes nothing."""
    from blender_addon import operators
    from blender_addon.blender.progress import ProgressDisplay

    class Process(operators.BakeProperties, operators.ExportProperties, operators.ThreadedStep):
        _stages_of = operators.COLMAP_BRIDGE_OT_process._stages_of
        job_label = "Processing"

        def __init__(self, out):
            self.source, self.directory, self.frames, self.holes = str(output), str(out), "", True
            self.resolution, self.padding, self.atlas, self.quality = SMALL["resolution"], SMALL["padding"], "smart", True
            self.obj_format, self.ply_format, self.glb_format, self.gltf_format = True, True, False, False
            self.units, self.up_axis, self.exr = "m", "Y", False
            self.reports = []

        def report(self, kind, text):
            self.reports.append((set(kind), text))

        def start(self, context):
            self._stage = None
            self._progress = ProgressDisplay(context, 1000, "test").__enter__()
            self._stages = self._stages_of(context, self._progress)

    blend_files.clear_scene()
    context = _Context()
    modal = Process(tmp_path / "modal")
    modal.start(context)
    assert _modal(modal, context) == {'FINISHED'}, modal.reports
    assert not context.window_manager.timers and len(context.window_manager.handlers) == 1
    assert not bpy.data.objects and any("Processed 1 frame(s)" in text for _, text in modal.reports)
    _same_deliverable(tmp_path / "modal", processed[0])
    cancelled = Process(tmp_path / "cancelled")
    cancelled.start(context)
    assert _modal(cancelled, context, cancel_during=texture_steps.BakeJob) == {'CANCELLED'}
    assert ({'WARNING'}, "Processing cancelled: nothing changed") in cancelled.reports
    assert not bpy.data.objects and sorted(p.name for p in tmp_path.iterdir()) == ["modal"]
