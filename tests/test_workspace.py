"""The dense workspace module, the matcher registry's coverage, the contract files and progress."""
import json
import shutil

import numpy as np
import pytest

from colmap_bridge.contract import image_names, manifest
from colmap_bridge.errors import WorkspaceError
from colmap_bridge.mvs.registry import MATCHER_NAMES, MATCHERS, covered, parse_matchers
from colmap_bridge.mvs.seedgrow.views import WorkspaceViews
from colmap_bridge.progress import Steps, TqdmProgress, Update
from colmap_bridge.workspace import (DenseWorkspace, WorkingVolume, matching_size, read_fusion_cfg,
                                     read_patch_match_cfg, read_workspace_meta, write_fusion_cfg,
                                     write_patch_match_cfg, write_workspace_meta)


def test_views_in_colmap_index_order_with_frame_and_camera(small_workspace):
    ws = DenseWorkspace(small_workspace.workspace)
    views = ws.views()
    ids = sorted(ws.reconstruction.images.values(), key=lambda im: im.image_id)
    assert [v.name for v in views] == [im.name for im in ids]
    assert {(v.frame, v.camera) for v in views} == {("000", c) for c in ("1A", "1B", "1C", "2A", "2B", "2C")}
    assert [v.name for v in ws.stereo_views()] == [v.name for v in views if v.name in ws.stereo_images]
    assert np.allclose(ws.centres(), [v.centre for v in views])
    with pytest.raises(WorkspaceError, match="nothing.png"):
        ws.view("nothing.png")


def test_both_matchers_load_images_at_one_size_with_k_scaled_per_axis(small_workspace):
    """The rule that both matchers' maps share a size holds by construction: one loader."""
    from colmap_bridge.mvs.patchmatch import CpuPatchMatch, PatchMatchOptions

    ws = DenseWorkspace(small_workspace.workspace)
    name = ws.stereo_images[0]
    full = ws.view(name)
    pm = CpuPatchMatch(ws.path, PatchMatchOptions(max_image_size=333)).view(name)
    meta = ws.meta.image_index()[name]
    sg = WorkspaceViews(ws.path, 333).view(*meta)
    assert pm.image.shape == sg.image.shape == (pm.height, pm.width) == (sg.height, sg.width)
    size = (333, round(full.height * 333 / full.width))
    assert (pm.width, pm.height) == matching_size(full.width, full.height, 333) == size
    assert np.array_equal(pm.K, sg.K) and np.array_equal(pm.K, ws.matching_view(name, 333).K)
    # per axis, by the rounded sizes' own ratios
    assert pm.K[0, 0] == full.K[0, 0] * (pm.width / full.width) and pm.K[1, 1] == full.K[1, 1] * (pm.height / full.height)
    assert sg.image.max() > 1 and pm.image.max() <= 1  # seed-and-grow: grey levels; PatchMatch: 0..1, shifted
    assert ws.matching_view(name, None) is full and ws.load(name).image.shape == (full.height, full.width)


def test_cfg_files_round_trip_and_a_broken_one_is_named(tmp_path):
    sources = {"frame_000/STEREO_1A_000.png": ["frame_000/STEREO_1B_000.png", "frame_000/STEREO_2A_000.png"]}
    write_patch_match_cfg(tmp_path, sources)
    write_fusion_cfg(tmp_path, list(sources))
    assert read_patch_match_cfg(tmp_path) == sources and read_fusion_cfg(tmp_path) == list(sources)
    (tmp_path / "stereo" / "patch-match.cfg").write_text("a.png\nb.png\nc.png\n")
    with pytest.raises(WorkspaceError, match="'c.png' has no line of source images"):
        read_patch_match_cfg(tmp_path)
    with pytest.raises(WorkspaceError, match="no stereo/fusion.cfg"):
        read_fusion_cfg(tmp_path / "elsewhere")


def test_workspace_json_round_trips_and_bad_fields_are_named(small_workspace, tmp_path):
    meta = read_workspace_meta(small_workspace.workspace)
    assert meta.pairs == [("1A", "1B"), ("2A", "2B")] and meta.roles["1C"] == "texture"
    # import writes every image's depth range (sparse points, else the working volume) and the volume
    assert set(meta.depth_ranges) == {n for images in meta.frames.values() for n in images.values()}
    assert all(near < 700 and far > 780 for near, far in meta.depth_ranges.values())  # the subject is 705..800 mm away
    assert np.linalg.norm(meta.working_volume.centre) < meta.working_volume.radius_mm and meta.masks == {}
    doc = json.loads((small_workspace.workspace / "workspace.json").read_text())
    assert list(meta.to_dict()) == list(doc)  # nothing optional is written when not known
    from dataclasses import replace

    more = replace(meta, depth_ranges={meta.frames["000"]["1A"]: (600.0, 900.0)},
                   working_volume=WorkingVolume((0.0, 0.0, 0.0), 150.0), masks={meta.frames["000"]["1A"]: "masks/1A.png"})
    write_workspace_meta(tmp_path, more)
    assert read_workspace_meta(tmp_path) == more
    one = DenseWorkspace(tmp_path)
    name = meta.frames["000"]["1A"]
    assert one.depth_range(name) == (600.0, 900.0) and one.mask_path(name) == tmp_path / "masks/1A.png"
    assert one.depth_range(meta.frames["000"]["1B"]) is None and one.mask_path(meta.frames["000"]["1B"]) is None
    for key, value, needle in (("pairs", [["1A"]], "[reference, source]"), ("roles", {"1A": "projector"}, "roles"),
                               ("version", 9, "version"), ("depth_ranges", {"x": [900, 600]}, "near < far"),
                               ("working_volume", {"centre": [0, 0], "radius_mm": 1}, "working_volume"),
                               ("pairs", [["1A", "9Z"]], "9Z")):
        bad = dict(doc, **{key: value})
        (tmp_path / "workspace.json").write_text(json.dumps(bad))
        with pytest.raises(WorkspaceError, match=f"field '{key}'") as err:
            read_workspace_meta(tmp_path)
        assert needle in str(err.value) and "workspace.json" in str(err.value)


def test_registry_says_which_images_each_matcher_covers(small_workspace, tmp_path):
    ws = DenseWorkspace(small_workspace.workspace)
    assert MATCHER_NAMES == ("patchmatch", "seedgrow") and parse_matchers(None) == MATCHER_NAMES
    assert MATCHERS["patchmatch"].covers(ws) == list(ws.sources)  # every stereo image with sources
    stereo = {ws.image_name("000", c) for c in ("1A", "1B", "2A", "2B")}
    assert set(MATCHERS["seedgrow"].covers(ws)) == stereo  # both cameras of each vertical pair
    assert MATCHERS["seedgrow"].writes_confidence and not MATCHERS["patchmatch"].writes_confidence
    files = MATCHERS["seedgrow"].map_files(ws, ws.image_name("000", "1A"))
    assert [p.relative_to(ws.path).parts[1] for p in files] == ["depth_maps", "normal_maps", "confidence_maps"]
    assert all(p.name.endswith(".seedgrow.bin") for p in files)
    assert len(covered(ws, MATCHER_NAMES)) == len(ws.sources) + 4
    # a rig whose second pair is gone: seed-and-grow covers only the paired cameras, PatchMatch still all
    copy = shutil.copytree(small_workspace.workspace, tmp_path / "ws")
    doc = json.loads((copy / "workspace.json").read_text())
    doc["pairs"] = [["1A", "1B"]]
    (copy / "workspace.json").write_text(json.dumps(doc))
    one = DenseWorkspace(copy)
    assert set(MATCHERS["seedgrow"].covers(one)) == {one.image_name("000", "1A"), one.image_name("000", "1B")}
    assert MATCHERS["patchmatch"].covers(one) == list(ws.sources)


@pytest.mark.parametrize("name, parts", [
    ("frame_000/STEREO_1A_000.bmp", ("STEREO", "1A", "000")),
    ("TEXTURE_2C_017.png", ("TEXTURE", "2C", "017")),
    ("take/stereo_cam-01_3.tif", ("stereo", "cam-01", "3")),
    ("STEREO_left_07_0001.png", ("STEREO", "left_07", "0001")),
    ("1A.png", None), ("STEREO_1A.png", None), ("MARKERS_1A.png", None), ("STEREO__000.png", None),
])
def test_image_name_grammar(name, parts):
    got = image_names.parse_image_name(name)
    assert (got.role, got.camera, got.frame) == parts if parts else got is None
    if parts:
        folder = name.rpartition("/")[0] or None
        assert image_names.image_name(*parts, name.rpartition(".")[2], folder).lower() == name.lower()


def test_manifest_writer_keeps_version_1_fields(tmp_path):
    (tmp_path / "frame_000").mkdir()
    entry = manifest.frame_entry(tmp_path, "000", workspace=tmp_path / "frame_000", fused=tmp_path / "frame_000" / "f.ply",
                                 mesh=tmp_path / "nothing.ply", report=tmp_path / "r.json", quality={"fused_points": 3})
    manifest.write_manifest(tmp_path, up=(0, 1, 0), roles={"1A": "stereo", "1C": "texture"}, pairs=[("1A", "1B")],
                            frames={"000": entry}, matchers=("patchmatch",), capture=tmp_path, bridge_version="x")
    doc = json.loads((tmp_path / "manifest.json").read_text())
    assert list(doc) == ["format", "version", "units", "up", "cameras", "pairs", "frames", "matchers", "bridge_version",
                         "capture", "written"]
    assert (doc["format"], doc["version"], doc["units"]) == ("colmap-bridge-output", 1, "mm")
    assert doc["frames"] == [{"name": "000", "workspace": "frame_000", "fused": None, "mesh": None, "report": None,
                              "quality": {"fused_points": 3}}]
    assert manifest.earlier_frames(tmp_path, lambda name: True) == {"000": doc["frames"][0]}


def test_progress_steps_and_the_tqdm_renderer(capsys):
    seen = []
    steps = Steps(seen.append, "patch-match", 3, "map")
    steps.start("a")
    steps.advance()
    steps.at(2, "c")
    steps.finish()
    assert [(u.done, u.item) for u in seen] == [(0, "a"), (1, ""), (2, "c"), (3, "")]
    Steps(None, "nobody", 2).advance()  # nobody watching is fine
    with TqdmProgress() as bars:
        bars(Update("frame 000", 0, 2, "import", "stage"))
        bars(Update("patch-match", 1, 4, "photometric 1A", "map"))
        bars(Update("frame 000", 2, 2, "report", "stage"))
    err = capsys.readouterr().err
    assert "frame 000: 100%" in err and "patch-match:  25%" in err and "1/4" in err
