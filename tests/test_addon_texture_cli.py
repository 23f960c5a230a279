"""Headless `process`, `bake`, `export`: `python -m blender_addon ...` in its own process and the
registered CLI function (what `blender -b -c colmap_bridge` calls) in this one, on the sample's
bridge output folder (ground-truth mesh as mesh.ply), with small textures."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_addon import cli  # noqa: E402
from blender_addon.blender import blend_files  # noqa: E402
from tests.fixtures import addon_support  # noqa: E402
from tests.fixtures.gltf_validator import validate, validator  # noqa: E402,F401 (the validator fixture)

FORMATS = ("obj", "mtl", "ply", "glb")


def run(*args):
    return subprocess.run([sys.executable, "-m", "blender_addon", *map(str, args)], capture_output=True, text=True,
                          cwd=addon_support.REPO, timeout=600)


def digest(folder) -> str:
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(folder)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def two_frames(tmp_path_factory):
    """The sample's output folder with a second frame (the same workspace and mesh under another name)."""
    source = addon_support.sample_output()
    root = tmp_path_factory.mktemp("two") / "out"
    shutil.copytree(source, root)
    manifest = json.loads((root / "manifest.json").read_text())
    manifest["frames"].append({**manifest["frames"][0], "name": "001", "fused": None})
    (root / "manifest.json").write_text(json.dumps(manifest))
    return root


@pytest.fixture(scope="module")
def processed(two_frames, tmp_path_factory):
    before = digest(two_frames)
    out = tmp_path_factory.mktemp("deliverable") / "face"
    clock = time.perf_counter()
    done = run("process", two_frames, "-o", out, "--frames", "000,001", "--resolution", "256", "--padding", "2")
    done.wall = time.perf_counter() - clock
    assert done.returncode == 0, done.stderr[-3000:]
    assert digest(two_frames) == before  # inputs never modified
    return out, done


def test_process_writes_one_deliverable_per_frame_with_every_format_and_the_quality_report(processed, two_frames):
    import trimesh
    from plyfile import PlyData

    from colmap_bridge.meshio import read_mesh

    out, done = processed
    v, f = read_mesh(two_frames / "frame_000" / "mesh.ply")
    assert sorted(p.name for p in out.iterdir()) == ["frame_000", "frame_001"]
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temporary left
    totals = []
    for frame in ("000", "001"):
        d = out / f"frame_{frame}"
        name = f"frame_{frame}"
        for ext in FORMATS:
            assert (d / "models" / f"{name}.{ext}").is_file(), ext
        assert (d / "models" / "gltf" / f"{name}.gltf").is_file()
        for tex in ("png", "exr"):
            assert (d / "textures" / f"{name}_albedo.{tex}").is_file()
        quality = json.loads((d / "metadata" / "quality.json").read_text())
        assert set(quality["psnr_db"]) == {"1C", "2C"} and min(quality["psnr_db"].values()) > 33
        bake = quality["bake"]
        assert bake["resolution"] == 256 and 0.5 < bake["textured_fraction"] <= 1.0
        assert set(quality["seams"]) >= {"seam_mean", "interior_mean"}
        assert quality["seams"]["seam_mean"] <= 1.5 * quality["seams"]["interior_mean"]
        # honest timings: the atlas, the quality re-render, every step and the whole command (issue 20)
        seconds, stages = quality["seconds"], bake["seconds"]
        assert stages["atlas"] > 0 and stages["quality re-render"] > 0
        assert seconds["of which atlas"] == stages["atlas"] and seconds["bake"] == stages["total"]
        assert stages["total"] == pytest.approx(sum(v for k, v in stages.items() if k != "total"), abs=0.01)
        parts = seconds["import"] + seconds["clean"] + seconds["fill holes"] + seconds["bake"] + seconds["export"]
        assert parts <= seconds["total"] + 0.05 < done.wall
        totals.append(seconds["total"])
        # the source map beside the texture, its legend in the quality report
        import cv2

        source = cv2.imread(str(d / "textures" / f"{name}_source.png"), cv2.IMREAD_UNCHANGED)
        assert source.shape == (256, 256) and set(np.unique(source)) <= {0, 1, 2, 255}
        assert quality["source_map"]["legend"]["1"] == "1C"
        steps = json.loads((d / "metadata" / "mesh_steps.json").read_text())
        assert set(steps["steps"]) == {"clean", "fill_holes"}
        log = (d / "logs" / "process.log").read_text()
        assert f"frame '{frame}'" in log and "bake:" in log and "fill_holes:" in log
        mesh = trimesh.load(d / "models" / f"{name}.obj", process=False)
        assert len(mesh.faces) == len(f) and mesh.visual.material.image.size == (256, 256)
        ply = PlyData.read(str(d / "models" / f"{name}.ply"))
        assert ply["vertex"].count == len(v) and ply["face"].count == len(f)
        assert {"red", "green", "blue"} <= set(ply["vertex"].data.dtype.names)
    assert "frame 001" in done.stdout
    assert totals[0] < totals[1]  # the command's time so far, at each frame's export


def test_process_glb_and_gltf_pass_the_khronos_validator(processed, validator):  # noqa: F811
    out, _ = processed
    for path in (out / "frame_000" / "models" / "frame_000.glb", out / "frame_000" / "models" / "gltf" / "frame_000.gltf"):
        issues = validate(validator, path)["issues"]
        assert issues["numErrors"] == 0, issues["messages"]


def test_import_bake_export_through_the_registered_command(tmp_path, capsys):
    """The same function `blender -b -c colmap_bridge` runs: import -> .blend, bake -> .blend, export."""
    source = addon_support.sample_output()
    scene, baked, out = tmp_path / "scene.blend", tmp_path / "baked.blend", tmp_path / "deliverable"
    assert cli.main(["import", str(source), "-o", str(scene), "--no-points", "--no-backgrounds"]) == 0
    assert cli.main(["bake", str(scene), "-o", str(baked), "--resolution", "128", "--padding", "1",
                     "--texture-format", "exr", "--report", str(tmp_path / "bake.json")]) == 0
    report = json.loads((tmp_path / "bake.json").read_text())
    (entry,) = report["objects"].values()
    assert min(entry["quality"]["psnr_db"].values()) > 30
    assert cli.main(["export", str(baked), "-o", str(out), "--formats", "ply,obj", "--units", "cm", "--no-exr"]) == 0
    models = sorted(p.suffix for p in (out / "models").iterdir())
    assert models == [".mtl", ".obj", ".ply"]
    from plyfile import PlyData

    from colmap_bridge.meshio import read_mesh

    v, _ = read_mesh(source / "frame_000" / "mesh.ply")
    ply = PlyData.read(str(next((out / "models").glob("*.ply"))))
    extent = np.ptp(np.stack([ply["vertex"][k] for k in "xyz"], axis=1), axis=0)
    assert np.sort(extent) == pytest.approx(np.sort(np.ptp(v, axis=0) / 10), rel=1e-3)  # mm -> cm
    assert "bake: 1 object(s)" in capsys.readouterr().out


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_bad_input_exits_2_with_one_line_naming_file_and_field(two_frames, tmp_path, capsys):
    out = tmp_path / "out"
    # the registered function: missing folder, unknown frame, a frame without mesh, output inside the input
    assert cli.main(["process", str(tmp_path / "nowhere"), "-o", str(out)]) == 2
    assert "nowhere" in _error_line(capsys)
    assert cli.main(["process", str(two_frames), "-o", str(out), "--frames", "007"]) == 2
    line = _error_line(capsys)
    assert "manifest.json" in line and "--frames" in line and "'007'" in line
    broken = tmp_path / "broken"
    shutil.copytree(two_frames, broken, ignore=shutil.ignore_patterns("workspace"))
    manifest = json.loads((broken / "manifest.json").read_text())
    shared = os.path.relpath(two_frames / "frame_000" / "workspace", broken)
    manifest["frames"][0]["workspace"] = manifest["frames"][1]["workspace"] = shared
    manifest["frames"][1]["mesh"] = None
    (broken / "manifest.json").write_text(json.dumps(manifest))
    assert cli.main(["process", str(broken), "-o", str(out), "--frames", "001"]) == 2
    line = _error_line(capsys)
    assert "manifest.json" in line and "frames[1].mesh" in line
    assert cli.main(["process", str(two_frames), "-o", str(two_frames / "deliverable")]) == 2
    assert "-o" in _error_line(capsys)
    assert cli.main(["process", str(two_frames), "-o", str(out), "--resolution", "3"]) == 2
    assert "--resolution" in _error_line(capsys)
    assert cli.main(["process", str(two_frames), "-o", str(out), "--formats", "obj,fbx"]) == 2
    assert "--formats" in _error_line(capsys)
    assert not out.exists()
    # a separate process: a manifest field the add-on cannot accept, no traceback, exit 2
    manifest["units"] = "inch"
    (broken / "manifest.json").write_text(json.dumps(manifest))
    done = run("process", broken, "-o", out)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    (line,) = done.stderr.strip().splitlines()
    assert "manifest.json" in line and "'units'" in line
    # bake / export of .blend files without an imported (or baked) mesh
    empty = tmp_path / "empty.blend"
    blend_files.clear_scene()
    blend_files.save_blend(empty)
    assert cli.main(["bake", str(empty), "-o", str(tmp_path / "b.blend")]) == 2
    assert "empty.blend" in _error_line(capsys)
    assert cli.main(["export", str(empty), "-o", str(out)]) == 2
    assert "empty.blend" in _error_line(capsys)
    assert not out.exists()
