"""The Blender wrappers (bpy module) give the same results as the numpy functions."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_addon.blender.mesh_arrays import arrays_from_mesh, mesh_from_arrays  # noqa: E402
from blender_addon.errors import SceneError  # noqa: E402
from blender_addon.blender.mesh_ops import clean_object, fill_holes_object, mm_per_unit_of, smooth_object  # noqa: E402
from blender_addon.geometry import HoleOptions, fill_holes, find_boundary_loops, punch_holes, shapes, smooth  # noqa: E402


@pytest.fixture()
def scene():
    bpy.ops.wm.read_homefile(use_empty=True)
    yield bpy.context.scene
    bpy.ops.wm.read_homefile(use_empty=True)


def add_object(scene, name, vertices_m, faces):
    obj = bpy.data.objects.new(name, mesh_from_arrays(name, vertices_m, faces))
    scene.collection.objects.link(obj)
    return obj


def punched_grid():
    v, f = shapes.grid(25, 25, spacing=1.0)  # mm
    v[:, 2] = 0.02 * (v[:, 0] - 12) ** 2
    return v, punch_holes(v, f, [[8.0, 8.0, 1.28], [16.0, 15.0, 0.32]], [5.0, 6.0])


def test_fill_holes_object_appends_the_same_patches_as_the_numpy_call(scene):
    v, f = punched_grid()
    obj = add_object(scene, "scan", v * 0.001, f)  # modelled in metres at scale 1
    polygons_before = len(obj.data.polygons)
    given_v, given_f = arrays_from_mesh(obj.data)
    report = fill_holes_object(obj, HoleOptions(max_diameter_mm=10.0))
    assert len(report.filled) == 2
    bv, bf = arrays_from_mesh(obj.data)
    assert len(find_boundary_loops(bf, len(bv))) == 1
    expected_v, expected_f, _ = fill_holes(given_v * 1000.0, given_f, HoleOptions(max_diameter_mm=10.0))
    assert len(obj.data.polygons) == polygons_before + len(expected_f) - len(f)
    assert np.allclose(bv * 1000.0, expected_v, atol=1e-3)
    assert np.array_equal(bf[len(given_f):], expected_f[len(given_f):])
    # thresholds are in mm although the mesh is in metres: a limit between the two holes' sizes
    # skips exactly one
    sizes = sorted(h.stats.diameter for h in report.holes)
    obj2 = add_object(scene, "scan2", v * 0.001, f)
    partial = fill_holes_object(obj2, HoleOptions(max_diameter_mm=0.5 * (sizes[0] + sizes[1])))
    assert len(partial.skipped) == 1 and len(partial.filled) == 1


def test_smooth_and_clean_objects(scene):
    clean, f = shapes.icosphere(3, 30.0)
    rng = np.random.default_rng(0)
    noisy = clean * (1 + rng.normal(0, 0.01, len(clean)))[:, None]
    obj = add_object(scene, "ball", noisy * 0.001, f)
    report = smooth_object(obj, preset=0)
    bv, _ = arrays_from_mesh(obj.data)
    expected, _ = smooth(noisy.astype(np.float32).astype(np.float64), f, preset=0)
    assert np.allclose(bv * 1000.0, expected, atol=1e-3) and report.vertices_moved == len(clean)
    soup = add_object(scene, "soup", (clean[f].reshape(-1, 3)) * 0.001, np.arange(3 * len(f)).reshape(-1, 3))
    cleanup = clean_object(soup)
    assert cleanup.merged_vertices == 3 * len(f) - len(clean) and len(soup.data.vertices) == len(clean)


def test_units_follow_the_object_scale_like_the_importer(scene):
    """The importer keeps the file's mm in the mesh with object scale 0.001: 1 mm per local unit.
    The same thresholds in mm must then skip the same hole as on the metre-scale copy."""
    v, f = punched_grid()
    sizes = sorted(h.stats.diameter for h in fill_holes(v, f)[2].holes)
    limit = HoleOptions(max_diameter_mm=0.5 * (sizes[0] + sizes[1]))
    imported = add_object(scene, "imported", v, f)
    imported.scale = (0.001,) * 3
    parent = bpy.data.objects.new("frame", None)
    scene.collection.objects.link(parent)
    parent.rotation_euler = (1.2, 0.3, 0.0)  # the import's Z-up root turns, it does not scale
    imported.parent = parent
    bpy.context.view_layer.update()
    assert mm_per_unit_of(imported) == pytest.approx(1.0)
    report = fill_holes_object(imported, limit)
    assert len(report.filled) == 1 and len(report.skipped) == 1
    assert report.skipped[0].stats.diameter == pytest.approx(sizes[1])  # diameters in mm, not 1000x
    metres = add_object(scene, "metres", v * 0.001, f)
    assert mm_per_unit_of(metres) == pytest.approx(1000.0)
    scene.unit_settings.scale_length = 0.01  # a Blender unit is a centimetre
    assert mm_per_unit_of(metres) == pytest.approx(10.0)
    scene.unit_settings.scale_length = 1.0
    metres.scale = (1.0, 2.0, 1.0)
    bpy.context.view_layer.update()
    with pytest.raises(SceneError, match="non-uniform scale"):
        fill_holes_object(metres, limit)


def test_new_vertices_take_their_colour_from_the_hole_rim(scene):
    v, f = punched_grid()
    obj = add_object(scene, "scan", v, f)
    obj.scale = (0.001,) * 3
    colour = obj.data.color_attributes.new("Col", "BYTE_COLOR", "POINT")
    rgba = np.tile(np.array([0.8, 0.4, 0.2, 1.0], np.float32), (len(v), 1))
    colour.data.foreach_set("color", rgba.ravel())
    n = len(obj.data.vertices)
    report = fill_holes_object(obj, HoleOptions(max_diameter_mm=10.0))
    assert len(report.filled) == 2
    out = np.empty(len(obj.data.vertices) * 4, np.float32)
    obj.data.color_attributes["Col"].data.foreach_get("color", out)
    out = out.reshape(-1, 4)
    assert len(out) > n and np.allclose(out[n:], out[0], atol=0.01)  # not the black default


def test_clean_keeps_vertex_colours(scene):
    v, f = shapes.grid(6, 6, spacing=1.0)
    soup_v = v[f].reshape(-1, 3)  # every triangle with its own corners
    obj = add_object(scene, "soup", soup_v, np.arange(len(soup_v)).reshape(-1, 3))
    obj.scale = (0.001,) * 3
    layer = obj.data.color_attributes.new("Col", "FLOAT_COLOR", "POINT")
    rgba = np.c_[soup_v[:, :2] / 5.0, np.zeros(len(soup_v)), np.ones(len(soup_v))].astype(np.float32)
    layer.data.foreach_set("color", rgba.ravel())
    report = clean_object(obj)
    assert report.merged_vertices == len(soup_v) - len(v)
    out = np.empty(len(obj.data.vertices) * 4, np.float32)
    obj.data.color_attributes["Col"].data.foreach_get("color", out)
    bv, _ = arrays_from_mesh(obj.data)
    assert np.allclose(out.reshape(-1, 4)[:, :2], bv[:, :2] / 5.0, atol=1e-6)  # each vertex kept its colour


def test_rim_edits_keep_uvs_colours_and_face_data_in_blender(scene):
    """A rim with a 2.25 mm edge (split) and a 0.02 mm one (merged): Blender's mesh gets the numpy
    call's faces (the unused mover dropped), split corners' UVs and split vertices' colours
    interpolated along their edge, pieces their face's data."""
    from blender_addon.blender.mesh_arrays import corner_uv_from_mesh
    from samples.holes import rim_scan

    v, f, tiny = rim_scan()
    uv_of = lambda p: p[:, :2] / 25.0 + [0.01, 0.02]  # noqa: E731  (linear: exact on split edges)
    colour_of = lambda p: np.c_[p[:, 0] / 25.0, p[:, 1] / 25.0, 0.5 + 0.0 * p[:, 0]]  # noqa: E731
    mesh = mesh_from_arrays("scan", v * 0.001, f, corner_uv=uv_of(v[f.ravel()]), vertex_colors=colour_of(v))
    part = mesh.attributes.new("part", "INT", "FACE")
    part.data.foreach_set("value", (np.arange(len(f)) % 7).astype(np.int32))
    obj = bpy.data.objects.new("scan", mesh)
    scene.collection.objects.link(obj)
    given_v, given_f = arrays_from_mesh(obj.data)
    report = fill_holes_object(obj)
    rim = report.rim
    assert len(rim.split_t) and len(rim.merged) and len(report.filled) == 1
    expected_v, expected_f, _ = fill_holes(given_v * 1000.0, given_f)
    stays = np.ones(len(expected_v), bool)
    stays[rim.merged[:, 0]] = False  # the movers go (loose vertices the input had stay)
    remap = np.cumsum(stays) - 1
    keep_v, keep_f = expected_v[stays], remap[expected_f]
    bv, bf = arrays_from_mesh(obj.data)
    assert len(bv) == len(expected_v) - len(rim.merged)
    assert np.allclose(bv * 1000.0, keep_v, atol=1e-3) and np.array_equal(bf, keep_f)
    n_edited = report.filled[0].first_face
    source = rim.face_source()
    uv = corner_uv_from_mesh(obj.data).reshape(-1, 3, 2)[:n_edited]
    truth = uv_of(bv[bf[:n_edited].ravel()] * 1000.0).reshape(-1, 3, 2)
    moved = np.isin(source, rim.changed_faces)
    assert np.abs(uv[~moved] - truth[~moved]).max() < 1e-6  # untouched polygons
    assert np.abs(uv[moved] - truth[moved]).max() < 0.02 / 25 + 1e-6  # split: exact; merged: the mover's UV
    pieces = np.isin(source, rim.piece_of)
    assert np.abs(uv[pieces] - truth[pieces]).max() < 1e-6
    values = np.empty(len(bf), np.int32)
    obj.data.attributes["part"].data.foreach_get("value", values)
    assert np.array_equal(values[:n_edited], source % 7)
    colours = np.empty(len(bv) * 4, np.float32)
    obj.data.color_attributes["Col"].data.foreach_get("color", colours)
    split = remap[len(v) + np.arange(len(rim.split_t))]
    assert np.abs(colours.reshape(-1, 4)[split, :3] - colour_of(bv[split] * 1000.0)).max() < 1e-5
    assert len(find_boundary_loops(bf, len(bv))) == 1


def test_rim_trims_drop_the_trimmed_vertices_in_blender(scene):
    """The 0.02 mm rim edge's extra vertex lifted off the surface, so it is trimmed, not merged:
    Blender's mesh is the numpy call's with the unused vertices (trimmed and merged-away) gone,
    the kept polygons' UVs as they were."""
    from blender_addon.blender.mesh_arrays import corner_uv_from_mesh
    from samples.holes import rim_scan

    v, f, tiny = rim_scan()
    v[tiny, 2] += 0.01
    uv_of = lambda p: p[:, :2] / 25.0 + [0.01, 0.02]  # noqa: E731
    obj = bpy.data.objects.new("scan", mesh_from_arrays("scan", v * 0.001, f, corner_uv=uv_of(v[f.ravel()])))
    scene.collection.objects.link(obj)
    given_v, given_f = arrays_from_mesh(obj.data)
    report = fill_holes_object(obj)
    rim = report.rim
    assert tiny in rim.trimmed and len(report.filled) == 1
    expected_v, expected_f, _ = fill_holes(given_v * 1000.0, given_f)
    stays = np.ones(len(expected_v), bool)
    stays[rim.unused_vertices] = False
    remap = np.cumsum(stays) - 1
    bv, bf = arrays_from_mesh(obj.data)
    assert np.allclose(bv * 1000.0, expected_v[stays], atol=1e-3) and np.array_equal(bf, remap[expected_f])
    n_edited = report.filled[0].first_face
    kept = ~np.isin(rim.face_source(), np.r_[rim.changed_faces, rim.piece_of])
    uv = corner_uv_from_mesh(obj.data).reshape(-1, 3, 2)[:n_edited]
    truth = uv_of(bv[bf[:n_edited].ravel()] * 1000.0).reshape(-1, 3, 2)
    assert np.abs(uv[kept] - truth[kept]).max() < 1e-6
    assert len(find_boundary_loops(bf, len(bv))) == 1
