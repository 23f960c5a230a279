"""The Clean / Fill Holes / Smooth operators inside Blender (bpy module, this process), on the
hole benchmark's punched face scan laid out as an import leaves it (mm data, object scale 0.001,
under a rotated root, next to a point cloud and a camera)."""
from __future__ import annotations

import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_addon import panels  # noqa: E402
from blender_addon.blender import blend_files  # noqa: E402
from blender_addon.blender.mesh_arrays import arrays_from_mesh  # noqa: E402
from blender_addon.blender.mesh_steps import FillHolesJob, mesh_targets  # noqa: E402
from blender_addon.geometry import Cancelled, HoleOptions, find_boundary_loops, loop_stats  # noqa: E402
from tests.fixtures import addon_support  # noqa: E402

STEPS = ("colmap_bridge.clean_mesh", "colmap_bridge.fill_holes", "colmap_bridge.smooth")


addon = pytest.fixture(scope="module", autouse=True, name="addon")(addon_support.registered_addon)


@pytest.fixture(scope="module")
def scan():
    return addon_support.punched_scan()


@pytest.fixture()
def objects(scan):
    blend_files.clear_scene()
    for text in list(bpy.data.texts):
        bpy.data.texts.remove(text)
    built = addon_support.add_scan_scene(scan[2], scan[3])
    select(built["scan"])
    return built


def select(*chosen):
    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj in chosen)
    bpy.context.view_layer.objects.active = chosen[0] if chosen else None


def vertices_of(obj):
    return arrays_from_mesh(obj.data)[0]


def snapshot_others(keep: str) -> dict:
    """Everything an operator on `keep` must not touch."""
    state = {}
    for obj in bpy.data.objects:
        if obj.name == keep:
            continue
        state[obj.name] = (obj.type, tuple(np.round(np.array(obj.matrix_world), 9).ravel()), dict(obj.items()),
                           vertices_of(obj).tobytes() if obj.type == 'MESH' else b"")
    state["_data"] = {name: len(getattr(bpy.data, name)) for name in ("objects", "meshes", "cameras", "materials")}
    return state


def expected_holes(scan) -> int:
    v, f = scan[2], scan[3]
    return len(find_boundary_loops(f, len(v))) - 1  # all loops but the outer border


def test_the_panel_rows_become_buttons_once_registered():
    assert set(STEPS) <= {idname for idname, _ in panels.LATER_STEPS}
    assert all(panels.operator_available(idname) for idname in STEPS)
    assert not panels.operator_available("colmap_bridge.no_such_step")


def test_fill_holes_closes_every_hole_in_mm_and_reports_it(objects, scan, capfd):
    truth_v, truth_f, v, f = scan
    scan_obj = objects["scan"]
    before = snapshot_others("scan")
    assert bpy.ops.colmap_bridge.fill_holes() == {'FINISHED'}
    out_v, out_f = arrays_from_mesh(scan_obj.data)
    loops = find_boundary_loops(out_f, len(out_v))
    assert len(loops) == 1  # only the outer border is left
    assert loop_stats(out_v, loops[0]).perimeter == pytest.approx(loop_stats(v, max(
        find_boundary_loops(f, len(v)), key=len)).perimeter)
    # the old mesh is kept as it was, the new vertices lie on the true face (mm, local units)
    assert np.allclose(out_v[:len(v)], v, atol=1e-4) and np.array_equal(out_f[:len(f)], f)
    from colmap_bridge.evaluate.distance import MeshDistance

    assert MeshDistance(truth_v, truth_f).query(out_v[len(v):]).mean() < 0.2

    report = json.loads(scan_obj["colmap_bridge_fill_holes"])
    holes = expected_holes(scan)
    assert (report["holes_found"], report["filled"], report["skipped"]) == (holes, holes, 0)
    assert report["new_vertices"] == len(out_v) - len(v) and report["new_faces"] == len(out_f) - len(f)
    text = json.loads(bpy.data.texts["colmap_bridge_fill_holes.json"].as_string())
    assert text["objects"]["scan"]["report"] == report and text["objects"]["scan"]["mm_per_unit"] == 1.0
    assert f"scan: {holes} holes found, {holes} filled, 0 skipped" in capfd.readouterr().out  # the INFO report
    assert snapshot_others("scan") == before


def test_holes_over_the_limits_are_skipped_and_named(objects, scan):
    assert bpy.ops.colmap_bridge.fill_holes(max_diameter=7.0, fairing_order='1') == {'FINISHED'}
    report = json.loads(objects["scan"]["colmap_bridge_fill_holes"])
    diameters = np.array([h["stats"]["diameter"] for h in report["holes"]])
    skipped = [h for h in report["holes"] if not h["filled"]]
    assert report["skipped"] == len(skipped) == int((diameters > 7.0).sum()) > 0
    assert all(h["reason"] == "wider than 7 mm" for h in skipped)
    out_v, out_f = arrays_from_mesh(objects["scan"].data)
    assert len(find_boundary_loops(out_f, len(out_v))) == 1 + len(skipped)


def test_undo_gives_back_the_punched_mesh_and_redo_the_filled_one(objects, scan):
    for idname in STEPS:
        group, name = idname.split(".")
        assert {'REGISTER', 'UNDO'} <= getattr(getattr(bpy.ops, group), name).bl_options
    polygons = len(objects["scan"].data.polygons)
    # background Blender makes no undo step for an operator by itself: the UI does; push both ends
    bpy.ops.ed.undo_push(message="before fill holes")
    assert bpy.ops.colmap_bridge.fill_holes() == {'FINISHED'}
    filled = len(bpy.data.objects["scan"].data.polygons)
    bpy.ops.ed.undo_push(message="Fill Holes")
    assert filled > polygons
    bpy.ops.ed.undo()
    restored = bpy.data.objects["scan"]  # undo reloads the data: old Python references are gone
    assert len(restored.data.polygons) == polygons
    assert np.allclose(vertices_of(restored), scan[2], atol=1e-4)
    assert "colmap_bridge_fill_holes" not in restored and "colmap_bridge_fill_holes.json" not in bpy.data.texts
    bpy.ops.ed.redo()
    again = bpy.data.objects["scan"]
    assert len(again.data.polygons) == filled and "colmap_bridge_fill_holes" in again


def test_a_cancelled_job_changes_nothing(objects, scan):
    scan_obj = objects["scan"]
    with pytest.raises(Cancelled):
        FillHolesJob([scan_obj], HoleOptions()).run(lambda fraction, message: fraction < 0.3)
    # in a thread, as the modal operator runs it: Esc (cancel) stops it at the next stage
    job = FillHolesJob([scan_obj], HoleOptions())
    job.cancel()
    job.start()
    while not job.finished():
        pass
    assert job.cancelled and job.results == []
    assert len(scan_obj.data.polygons) == len(scan[3]) and "colmap_bridge_fill_holes" not in scan_obj
    # uncancelled, the thread gives what the blocking run gives
    threaded = FillHolesJob([scan_obj], HoleOptions()).start()
    while not threaded.finished():
        pass
    assert threaded.fraction == 1.0 and not threaded.cancelled
    run = threaded.apply()
    assert run.objects["scan"]["report"]["filled"] == expected_holes(scan)


def test_targets_are_selected_meshes_with_faces_and_poll_says_why(objects):
    scan_obj, points, camera = objects["scan"], objects["points"], objects["camera"]
    select(points, scan_obj, camera)
    assert mesh_targets(bpy.context) == [scan_obj]  # the point cloud has no faces
    select(camera)
    assert not bpy.ops.colmap_bridge.fill_holes.poll()
    select(scan_obj)
    assert bpy.ops.colmap_bridge.smooth.poll()


def test_smooth_presets_move_the_surface_but_not_the_border(objects, scan):
    v = scan[2]
    border = max(find_boundary_loops(scan[3], len(v)), key=len)
    moved = {}
    for preset in ('0', '2'):
        bpy.data.objects["scan"].data.vertices.foreach_set("co", v.astype(np.float32).ravel())
        assert bpy.ops.colmap_bridge.smooth(preset=preset) == {'FINISHED'}
        report = json.loads(objects["scan"]["colmap_bridge_smooth"])
        out = vertices_of(objects["scan"])
        assert np.allclose(out[border], v[border], atol=1e-5)
        moved[preset] = np.linalg.norm(out - v, axis=1).mean()
        assert report["mean_displacement"] == pytest.approx(moved[preset], rel=1e-3)  # mm, the local unit
        assert report["method"] == ("taubin" if preset == '0' else "bilateral")
    assert 0 < moved['0'] < 0.2 and moved['2'] > moved['0']
    assert bpy.ops.colmap_bridge.smooth(preset='0', method='laplacian', iterations=3) == {'FINISHED'}
    report = json.loads(objects["scan"]["colmap_bridge_smooth"])
    assert (report["method"], report["iterations"]) == ("laplacian", 3)


def test_clean_works_on_every_selected_mesh(objects, scan):
    v, f = scan[2], scan[3]
    from blender_addon.blender.mesh_arrays import mesh_from_arrays

    patch = f[np.linalg.norm(v[f].mean(axis=1) - v[f[0]].mean(axis=0), axis=1) < 15.0]
    soup_v = v[patch].reshape(-1, 3)  # a piece of the scan, each triangle with its own corners
    soup = bpy.data.objects.new("soup", mesh_from_arrays("soup", soup_v, np.arange(len(soup_v)).reshape(-1, 3)))
    bpy.context.scene.collection.objects.link(soup)
    soup.scale = (0.001,) * 3
    select(soup, objects["scan"])
    assert bpy.ops.colmap_bridge.clean_mesh(min_island_faces=0) == {'FINISHED'}
    report = json.loads(soup["colmap_bridge_clean"])
    assert report["merged_vertices"] == len(soup_v) - len(np.unique(patch))
    assert len(soup.data.vertices) == len(np.unique(patch)) + report["vertex_copies_added"]
    assert len(soup.data.polygons) == len(patch)
    text = json.loads(bpy.data.texts["colmap_bridge_clean.json"].as_string())
    assert set(text["objects"]) == {"soup", "scan"}


def test_a_non_uniform_scale_is_an_error_that_changes_nothing(objects):
    objects["scan"].scale = (0.001, 0.002, 0.001)
    polygons = len(objects["scan"].data.polygons)
    with pytest.raises(RuntimeError, match="non-uniform scale"):
        bpy.ops.colmap_bridge.fill_holes()
    assert len(objects["scan"].data.polygons) == polygons and not bpy.data.texts
