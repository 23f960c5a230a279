"""Headless `fill-holes`, `smooth`, `clean`: `python -m blender_addon ...` in its own process on a
PLY, and the registered CLI function (what `blender -b -c colmap_bridge` calls) on a .blend."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_addon import cli  # noqa: E402
from blender_addon.blender import blend_files  # noqa: E402
from blender_addon.geometry import find_boundary_loops  # noqa: E402
from colmap_bridge.meshio import read_mesh, read_ply, write_ply  # noqa: E402
from tests.fixtures import addon_support  # noqa: E402


def run(*args):
    return subprocess.run([sys.executable, "-m", "blender_addon", *map(str, args)], capture_output=True, text=True,
                          cwd=addon_support.REPO, timeout=300)


@pytest.fixture(scope="module")
def scan():
    return addon_support.punched_scan()


@pytest.fixture(scope="module")
def scan_ply(scan, tmp_path_factory):
    """The punched scan as a bridge mesh.ply (mm) with vertex colours."""
    _, _, v, f = scan
    path = tmp_path_factory.mktemp("ply") / "mesh.ply"
    shade = (128 + 100 * np.tanh(v[:, 0] / 50.0)).astype(np.uint8)
    write_ply(path, v.astype("f4"), f, vertex_props={"red": shade, "green": np.full(len(v), 90, np.uint8),
                                                     "blue": (255 - shade).astype(np.uint8)})
    return path


@pytest.fixture(scope="module")
def scan_blend(scan, tmp_path_factory):
    """A .blend laid out like an import: the scan (mm at scale 0.001), a point cloud and a camera."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_support.add_scan_scene(scan[2], scan[3])
    return blend_files.save_blend(tmp_path_factory.mktemp("blend") / "scene.blend")


def holes_left(vertices, faces) -> int:
    return len(find_boundary_loops(faces, len(vertices))) - 1


def test_fill_holes_on_a_ply_writes_the_filled_mesh_in_mm(scan, scan_ply, tmp_path):
    _, _, v, f = scan
    out, report_path = tmp_path / "filled.ply", tmp_path / "report.json"
    done = run("fill-holes", scan_ply, "-o", out, "--report", report_path)
    assert done.returncode == 0, done.stderr
    out_v, out_f = read_mesh(out)
    assert holes_left(v, f) == 13 and holes_left(out_v, out_f) == 0
    assert np.allclose(out_v[:len(v)], v, atol=1e-3)  # millimetres and the file's axes, as it came in
    report = json.loads(report_path.read_text())
    entry = report["objects"]["mesh"]
    assert report["step"] == "fill_holes" and entry["mm_per_unit"] == 1.0
    assert (entry["report"]["holes_found"], entry["report"]["filled"], entry["report"]["skipped"]) == (13, 13, 0)
    assert len(out_f) == len(f) + entry["report"]["new_faces"]
    assert "mesh: 13 holes found, 13 filled, 0 skipped" in done.stdout
    # colours come along, and the patches are coloured from their rims (not black)
    vertex = read_ply(out)["vertex"]
    red = np.asarray(vertex["red"])
    given = (128 + 100 * np.tanh(v[:, 0] / 50.0)).astype(np.uint8)
    assert np.array_equal(red[:len(v)], given)  # a .ply to a .ply keeps the file's own values
    assert red[len(v):].min() > 20
    assert sorted(p.name for p in tmp_path.iterdir()) == ["filled.ply", "report.json"]  # no temporary files


def test_smooth_on_a_ply_keeps_faces_and_border(scan, scan_ply, tmp_path):
    _, _, v, f = scan
    out = tmp_path / "smooth.ply"
    done = run("smooth", scan_ply, "-o", out, "--preset", "2")
    assert done.returncode == 0, done.stderr
    out_v, out_f = read_mesh(out)
    assert np.array_equal(out_f, f)
    border = max(find_boundary_loops(f, len(v)), key=len)
    moved = np.linalg.norm(out_v - v, axis=1)
    assert moved[border].max() < 1e-3 and 0.001 < moved.mean() < 0.5  # mm
    assert "smoothing (bilateral" in done.stdout


@pytest.fixture(scope="module")
def double_ply(scan, tmp_path_factory):
    """The punched scan as a scanner might write it: double coordinates, float normals, RGB colours."""
    _, _, v, f = scan
    path = tmp_path_factory.mktemp("double") / "scan.ply"
    normals = np.zeros_like(v)
    for k in range(3):
        np.add.at(normals, f[:, k], np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]))
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    shade = (128 + 100 * np.tanh(v[:, 0] / 50.0)).astype(np.uint8)
    # a millionth of a millimetre below float32's resolution at 100 mm
    v = v + 1e-6 * np.sin(np.arange(len(v)))[:, None]
    write_ply(path, v, f, vertex_props={"nx": normals[:, 0].astype("f4"), "ny": normals[:, 1].astype("f4"),
                                        "nz": normals[:, 2].astype("f4"), "red": shade,
                                        "green": np.full(len(v), 90, np.uint8), "blue": (255 - shade).astype(np.uint8)})
    return path, v, f, normals


@pytest.mark.parametrize("step", ["fill-holes", "smooth", "clean"])
def test_mesh_steps_keep_the_plys_vertex_properties(step, double_ply, tmp_path):
    """Each step writes the input's vertex layout (double positions, normals, colours, no alpha): kept
    vertices bit for bit, moved or new ones with recomputed normals and rim colours (issue 20)."""
    from plyfile import PlyData

    path, v, f, normals = double_ply
    out = tmp_path / "out.ply"
    done = run(step, path, "-o", out)
    assert done.returncode == 0, done.stderr
    given, got = PlyData.read(str(path))["vertex"], PlyData.read(str(out))["vertex"]
    assert [(p.name, p.val_dtype) for p in got.properties] == [(p.name, p.val_dtype) for p in given.properties]
    xyz = np.stack([got[c] for c in "xyz"], axis=1)
    n_out = np.stack([got[c] for c in ("nx", "ny", "nz")], axis=1).astype(np.float64)
    faces = np.stack(PlyData.read(str(out))["face"]["vertex_indices"])
    assert xyz.dtype == np.float64 and np.allclose(np.linalg.norm(n_out[np.unique(faces)], axis=1), 1, atol=1e-5)
    if step == "fill-holes":
        assert np.array_equal(xyz[:len(v)], v)  # bit for bit, not rounded through float32
        assert np.array_equal(n_out[:len(v)], normals.astype("f4"))
        assert np.array_equal(got["red"][:len(v)], given["red"]) and got["red"][len(v):].min() > 20
        # new normals point like the old ones next to them
        from scipy.spatial import cKDTree

        used = np.unique(f)
        _, nearest = cKDTree(v[used]).query(xyz[len(v):])
        assert np.einsum("ij,ij->i", n_out[len(v):], normals[used[nearest]]).min() > 0.8
        assert len(faces) > len(f) and holes_left(xyz, faces) == 0
    elif step == "smooth":
        assert np.array_equal(faces, f) and 0 < np.linalg.norm(xyz - v, axis=1).max() < 0.5
        assert np.einsum("ij,ij->i", n_out, normals).min() > 0.9  # recomputed, same side
    else:
        used = np.unique(faces)
        assert len(faces) <= len(f) and np.isin(xyz[used].view([("", np.float64)] * 3), v.view([("", np.float64)] * 3)).all()


def test_fill_holes_and_clean_on_a_blend(scan, scan_blend, tmp_path, capsys):
    out, report_path = tmp_path / "filled.blend", tmp_path / "report.json"
    digest = scan_blend.read_bytes()
    assert cli.main(["fill-holes", str(scan_blend), "-o", str(out), "--object", "scan", "--max-diameter", "7",
                     "--report", str(report_path)]) == 0
    assert scan_blend.read_bytes() == digest  # the input is never written
    report = json.loads(report_path.read_text())["objects"]["scan"]["report"]
    skipped = [h for h in report["holes"] if not h["filled"]]
    assert report["skipped"] == len(skipped) > 0 and report["filled"] == 13 - len(skipped)
    assert all(h["stats"]["diameter"] > 7 and h["reason"] == "wider than 7 mm" for h in skipped)
    bpy.ops.wm.open_mainfile(filepath=str(out))
    scan_obj = bpy.data.objects["scan"]
    assert json.loads(scan_obj["colmap_bridge_fill_holes"]) == report
    assert len(scan_obj.data.polygons) == len(scan[3]) + report["new_faces"]
    assert len(bpy.data.objects["points"].data.vertices) == len(scan[2][::7])  # the point cloud is untouched
    assert tuple(scan_obj.scale) == pytest.approx((0.001,) * 3)
    # without --object: every mesh with faces (the point cloud has none)
    cleaned = tmp_path / "clean.blend"
    assert cli.main(["clean", str(out), "-o", str(cleaned)]) == 0
    assert "scan: mesh cleanup" in capsys.readouterr().out
    bpy.ops.wm.open_mainfile(filepath=str(cleaned))
    assert "colmap_bridge_clean" in bpy.data.objects["scan"] and "colmap_bridge_clean" not in bpy.data.objects["points"]
    # two meshes do not fit one PLY
    second = bpy.data.objects.new("scan.001", bpy.data.objects["scan"].data.copy())
    bpy.context.scene.collection.objects.link(second)
    two = blend_files.save_blend(tmp_path / "two.blend")
    assert cli.main(["smooth", str(two), "-o", str(tmp_path / "two.ply")]) == 2
    assert "two.ply: field '-o': a .ply holds one mesh, but 2 were chosen" in capsys.readouterr().err
    assert not (tmp_path / "two.ply").exists()


BAD = {
    "missing input": (["fill-holes", "{tmp}/nothing.ply", "-o", "{tmp}/o.ply"], "nothing.ply: field 'input': missing"),
    "not a mesh file": (["fill-holes", "{tmp}/notes.txt", "-o", "{tmp}/o.ply"], "notes.txt: field 'input': expected a .blend"),
    "unknown object": (["fill-holes", "{blend}", "-o", "{tmp}/o.blend", "--object", "head"], "field '--object': no mesh object with faces named 'head'"),
    "unknown second object": (["fill-holes", "{blend}", "-o", "{tmp}/o.blend", "--object", "scan", "--object",
                               "scan2"], "field '--object': no mesh object with faces named 'scan2'; "
                                         "expected one of ['scan']"),
    "output is the input": (["smooth", "{ply}", "-o", "{ply}"], "field '-o': is the input file"),
    "output folder missing": (["smooth", "{ply}", "-o", "{tmp}/no/o.ply"], "field '-o': the folder"),
    "bad output type": (["smooth", "{ply}", "-o", "{tmp}/o.obj"], "o.obj: field '-o': expected a .blend or .ply"),
    "too few edges": (["fill-holes", "{ply}", "-o", "{tmp}/o.ply", "--max-edges", "2"], "--max-edges: '2'"),
    "not a number": (["fill-holes", "{ply}", "-o", "{tmp}/o.ply", "--max-diameter", "wide"], "--max-diameter"),
    "unknown preset": (["smooth", "{ply}", "-o", "{tmp}/o.ply", "--preset", "1"], "--preset"),
    "truncated ply": (["fill-holes", "{tmp}/cut.ply", "-o", "{tmp}/o.ply"], "cut.ply: truncated"),
    "broken blend": (["clean", "{tmp}/broken.blend", "-o", "{tmp}/o.blend"], "broken.blend: field 'input': not a readable"),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(case, scan_ply, scan_blend, tmp_path, capsys):
    args, expected = BAD[case]
    (tmp_path / "notes.txt").write_text("hello")
    data = scan_ply.read_bytes()
    (tmp_path / "cut.ply").write_bytes(data[: len(data) // 2])
    (tmp_path / "broken.blend").write_bytes(b"BLENDER-v500" + b"\0" * 64)
    ply = tmp_path / "mesh.ply"
    ply.write_bytes(data)
    before = sorted(p.name for p in tmp_path.iterdir())
    argv = [a.format(tmp=tmp_path, blend=scan_blend, ply=ply) for a in args]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert expected in err and "Traceback" not in err and len(err.splitlines()) == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before and ply.read_bytes() == data


def test_python_m_bad_input_is_one_line_too(tmp_path):
    done = run("fill-holes", tmp_path / "nothing.blend", "-o", tmp_path / "o.blend")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines() == [f"colmap_bridge: error: {tmp_path / 'nothing.blend'}: field 'input': missing, "
                                                "expected an existing .blend file"]


def test_fill_holes_on_a_ply_interpolates_split_vertices_and_drops_merged_ones(tmp_path):
    """A rim with a 2.25 mm edge (split) and a 0.02 mm one (merged): the split vertices take colour and
    normal from their edge's ends, the merged-away vertex leaves the file, all else stays."""
    from plyfile import PlyData

    from samples.holes import rim_scan

    v, f, _ = rim_scan()
    used = np.unique(f)
    v, f = v[used], np.searchsorted(used, f)  # no loose vertices in the input file
    red = (40 + 8 * v[:, 0]).astype(np.uint8)
    normal = np.c_[0.1 * np.sin(v[:, 0]), 0.1 * np.cos(v[:, 1]), np.ones(len(v))]
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    path, out, report_path = tmp_path / "rim.ply", tmp_path / "out.ply", tmp_path / "report.json"
    write_ply(path, v, f, vertex_props={"nx": normal[:, 0].astype("f4"), "ny": normal[:, 1].astype("f4"),
                                        "nz": normal[:, 2].astype("f4"), "red": red})
    done = run("fill-holes", path, "-o", out, "--report", report_path)
    assert done.returncode == 0, done.stderr
    rim = json.loads(report_path.read_text())["objects"]["rim"]["report"]["rim"]
    assert rim["split_vertices"] >= 1 and rim["merged_vertices"] >= 1
    got = PlyData.read(str(out))["vertex"]
    xyz = np.stack([got[c] for c in "xyz"], axis=1)
    faces = np.stack(PlyData.read(str(out))["face"]["vertex_indices"])
    assert len(np.unique(faces)) == len(xyz)  # the merged-away vertex is not left loose
    stays = np.setdiff1d(np.arange(len(v)), [m for m, _ in rim["merged"]])
    assert np.array_equal(xyz[:len(stays)], v[stays])
    edges, t = np.array(rim["split_edges"]), np.array(rim["split_t"])[:, None]
    at = len(stays) + np.arange(len(t))
    assert np.abs(xyz[at] - ((1 - t) * v[edges[:, 0]] + t * v[edges[:, 1]])).max() < 1e-12
    assert np.abs(got["red"][at].astype(float) - ((1 - t[:, 0]) * red[edges[:, 0]] + t[:, 0] * red[edges[:, 1]])
                  ).max() <= 0.5
    n_split = np.stack([got[c][at] for c in ("nx", "ny", "nz")], axis=1)
    lerp = (1 - t) * normal[edges[:, 0]] + t * normal[edges[:, 1]]
    assert np.abs(n_split - lerp / np.linalg.norm(lerp, axis=1, keepdims=True)).max() < 1e-6
    assert holes_left(xyz, faces) == 0
