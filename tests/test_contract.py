"""The bridge's writers and the add-on's readers on the same files (manifest.json, workspace.json)
and the same image names: the contract is what the two sides do, not a copy kept by each."""
from pathlib import Path

import pytest

from blender_addon.io import image_names as addon_names
from blender_addon.io.manifest import read_manifest
from blender_addon.io.workspace import read_workspace_info
from colmap_bridge.contract import image_names, manifest
from colmap_bridge.contract.workspace_meta import WorkingVolume, WorkspaceMeta, write_workspace_meta

NAMES = ["frame_000/STEREO_1A_000.png", "frame_000/TEXTURE_1C_000.png", "TEXTURE_2C_017.bmp",
         "take_2/stereo_cam3_0004.jpg", "frame_000/STEREO_cam-01_000.png", "STEREO_left_07_0003.png",
         "frame_000/cam01.png", "left.png", "frame_000/STEREO_1A.png", "frame_000/STEREO__000.png",
         "frame_000/TEXTURE_1C-_000.png"]


@pytest.mark.parametrize("name", NAMES)
def test_one_image_name_grammar_on_both_sides(name):
    bridge = image_names.parse_image_name(name)
    addon = addon_names.parse_image_name(name)
    if bridge is None:  # not ROLE_CAMERA_FRAME: the add-on falls back to the file's stem, without a role
        assert addon.role is None and addon.camera == Path(name).stem
    else:
        assert (addon.role, addon.camera, addon.frame) == (bridge.role.lower(), bridge.camera, bridge.frame)


def test_the_addon_reads_the_manifest_the_bridge_writes(tmp_path):
    frames = {}
    for key in ("000", "001"):
        folder = tmp_path / f"frame_{key}"
        (folder / "workspace").mkdir(parents=True)
        for f in ("fused.ply", "mesh.ply", "report.json"):
            (folder / f).write_text("x")
        frames[key] = manifest.frame_entry(tmp_path, key, workspace=folder / "workspace", fused=folder / "fused.ply",
                                           mesh=folder / "mesh.ply", report=folder / "report.json",
                                           quality={"fused_points": 1})
    path = manifest.write_manifest(tmp_path, up=(0.0, 1.0, 0.0), roles={"1A": "stereo", "1B": "stereo", "1C": "texture"},
                                   pairs=[("1A", "1B")], frames=frames, matchers=("patchmatch", "seedgrow"),
                                   capture=tmp_path, bridge_version="test")
    got = read_manifest(path)
    assert got.units == "mm" and got.up == (0.0, 1.0, 0.0) and got.pairs == [("1A", "1B")]
    assert got.roles == {"1A": "stereo", "1B": "stereo", "1C": "texture"}
    assert [f.name for f in got.frames] == ["000", "001"]
    assert got.frames[1].workspace == tmp_path / "frame_001" / "workspace" and got.frames[1].mesh.is_file()


def test_the_addon_reads_the_workspace_json_the_bridge_writes(tmp_path):
    meta = WorkspaceMeta(frames={"000": {"1A": "frame_000/STEREO_1A_000.png", "1C": "frame_000/TEXTURE_1C_000.png"}},
                         roles={"1A": "stereo", "1C": "texture"}, pairs=[], capture="/capture", bridge_version="test",
                         depth_ranges={"frame_000/STEREO_1A_000.png": (600.0, 950.0)},
                         working_volume=WorkingVolume((0.0, 0.0, 0.0), 150.0))  # optional fields do not disturb it
    write_workspace_meta(tmp_path, meta)
    info = read_workspace_info(tmp_path)
    assert info.units == "mm" and info.frames == meta.frames and info.roles == meta.roles and info.pairs == []
