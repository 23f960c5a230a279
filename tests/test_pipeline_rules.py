"""The rules around the matchers: which run on a frame (auto), which maps fusion takes, where each
image's depth range comes from, and the command line's --depth-range / --bbox. Small synthetic rig."""
import json
import shutil

import numpy as np
import pycolmap
import pytest

from colmap_bridge.cli import main
from colmap_bridge.colmap_model.depth_ranges import image_depth_ranges
from colmap_bridge.errors import OptionsError
from colmap_bridge.fusion.workspace import fused_maps
from colmap_bridge.pipeline.matchers import frame_matchers
from colmap_bridge.rig import load_capture
from colmap_bridge.rig.volume import box_volume, frustum_volume
from colmap_bridge.workspace import DenseWorkspace


def _with_pairs(small_workspace, tmp_path, pairs):
    copy = shutil.copytree(small_workspace.workspace, tmp_path / "ws")
    doc = json.loads((copy / "workspace.json").read_text())
    doc["pairs"] = pairs
    (copy / "workspace.json").write_text(json.dumps(doc))
    return DenseWorkspace(copy)


def test_auto_runs_patchmatch_everywhere_and_seedgrow_where_there_are_pairs(small_workspace, tmp_path):
    ws = DenseWorkspace(small_workspace.workspace)
    assert frame_matchers(ws, None).names == ("patchmatch", "seedgrow")
    alone = _with_pairs(small_workspace, tmp_path, [])
    chosen = frame_matchers(alone, None)
    assert chosen.names == ("patchmatch",) and chosen.warnings == []  # a rig of singles is normal
    asked = frame_matchers(alone, ("patchmatch", "seedgrow"))
    assert asked.names == ("patchmatch",) and "no stereo pair" in asked.warnings[0]
    with pytest.raises(OptionsError, match="field 'matchers'"):
        frame_matchers(alone, ("seedgrow",))


def test_fusion_takes_the_maps_each_matcher_covers(small_workspace, tmp_path):
    one = _with_pairs(small_workspace, tmp_path, [["1A", "1B"]])
    maps = fused_maps(one, ("patchmatch", "seedgrow"))
    paired = {one.image_name("000", "1A"), one.image_name("000", "1B")}
    assert {im for im, m in maps if m == "seedgrow"} == paired  # cameras in no pair: PatchMatch alone
    assert {im for im, m in maps if m == "patchmatch"} == set(one.stereo_images)


def test_depth_ranges_from_sparse_points_else_the_volume_else_given(small_capture, small_workspace):
    capture = load_capture(small_capture)
    rec = pycolmap.Reconstruction(str(small_workspace.workspace / "sparse"))
    volume = frustum_volume(capture.rig.stereo_cameras)
    truth = (705.0, 780.0)  # the subject's nearest point and most of its rim (800 mm) from every camera, mm
    sparse = image_depth_ranges(capture, rec, volume)
    stereo = set(DenseWorkspace(small_workspace.workspace).stereo_images)
    assert not sparse.missing and {sparse.source[n] for n in stereo} == {"sparse points"}
    assert all(near < truth[0] and far > truth[1] and far - near < 400 for n, (near, far) in sparse.ranges.items()
               if n in stereo)
    # texture cameras take no part in matching, so no sparse points: their range comes from the volume
    assert {sparse.source[n] for n in set(sparse.ranges) - stereo} == {"working volume"}
    # no sparse points at all (a textureless subject): the part of the working volume each camera sees
    bare = image_depth_ranges(capture, pycolmap.Reconstruction(), volume)
    assert set(bare.source.values()) == {"working volume"}
    assert all(near < truth[0] and far > truth[1] for near, far in bare.ranges.values())
    # a user box in front of the subject gives that box's range, and a given range is taken as it is
    boxed = image_depth_ranges(capture, pycolmap.Reconstruction(), box_volume([-60, -60, -60], [60, 60, 60]))
    distance = {capture.image_name(p): np.linalg.norm(capture.rig.camera(c).center)
                for c, p in capture.frames[0].images.items()}
    half_diagonal = 60 * np.sqrt(3)  # the box's corners, plus a sample spacing of padding at most
    assert all(distance[n] - half_diagonal - 10 < near < distance[n] - 60 and
               distance[n] + 60 < far < distance[n] + half_diagonal + 10 for n, (near, far) in boxed.ranges.items())
    given = image_depth_ranges(capture, rec, volume, (500.0, 1000.0))
    assert set(given.ranges.values()) == {(500.0, 1000.0)} and set(given.source.values()) == {"given"}


@pytest.mark.parametrize("argv, needle", [
    (["--depth-range", "900", "600"], "depth_range"),
    (["--depth-range", "-1", "600"], "depth_range"),
    (["--bbox", "0", "0", "0", "10", "-10", "10"], "bbox"),
])
def test_cli_bad_ranges_exit_2_with_one_line(small_capture, tmp_path, capsys, argv, needle):
    code = main(["reconstruct", str(small_capture), "-o", str(tmp_path / "out"), "-q"] + argv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and needle in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_validate_rig_takes_a_box(small_capture, capsys):
    assert main(["validate-rig", str(small_capture), "--bbox", "-50", "-50", "-50", "50", "50", "50"]) == 0
    out = capsys.readouterr().out
    assert "working volume (box)" in out and "rig OK" in out
