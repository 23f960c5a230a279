"""``reconstruct`` end to end on the small synthetic rig: layout, manifest, skipping, forcing,
interruption, the command line. Matching runs at a quarter of the capture's pixels to stay fast."""
import json
import os
import signal
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from colmap_bridge import ReconstructOptions, reconstruct
from colmap_bridge.cancel import CancelToken, Cancelled
from colmap_bridge.cli import main
from colmap_bridge.errors import OptionsError
from colmap_bridge.fusion.cloud import read_fused
from colmap_bridge.meshio import read_ply
from colmap_bridge.pipeline.options import STAGES
from samples.standin import StandIn, ellipsoid_truth, write_standin_maps
from samples.synthetic import Ellipsoid

from .fixtures.meshes import ellipsoid_mesh

SIZE = 320
OPTIONS = ReconstructOptions(max_image_size=SIZE, matchers=("patchmatch",), gt=None)


@pytest.fixture(scope="module")
def built(small_capture, tmp_path_factory):
    out = tmp_path_factory.mktemp("recon") / "out"
    result = reconstruct(small_capture, out, OPTIONS)
    return out, result


def _snapshot(root: Path) -> dict[str, int]:
    return {p.relative_to(root).as_posix(): p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


def _no_temporaries(root: Path):
    left = [p for p in root.rglob("*") if p.name.startswith((".tmp-", ".old-"))]
    assert not left, left


def test_output_layout_and_manifest(built):
    out, result = built
    doc = json.loads((out / "manifest.json").read_text())
    assert doc["format"] == "colmap-bridge-output" and doc["version"] == 1 and doc["units"] == "mm"
    assert np.isclose(np.linalg.norm(doc["up"]), 1) and doc["up"][1] > 0.99  # the synthetic rig's world y is up
    assert doc["cameras"] == {c: {"role": "texture" if c.endswith("C") else "stereo"} for c in
                              ("1A", "1B", "1C", "2A", "2B", "2C")}
    assert sorted(map(sorted, doc["pairs"])) == [["1A", "1B"], ["2A", "2B"]]
    (frame,) = doc["frames"]
    assert frame["name"] == "000" and frame["workspace"] == "frame_000/workspace"
    assert (frame["fused"], frame["mesh"], frame["report"]) == ("frame_000/fused.ply", "frame_000/mesh.ply",
                                                                 "frame_000/report.json")
    assert frame["quality"]["manifold"] and frame["quality"]["fused_points"] > 5000
    f = out / "frame_000"
    for name in ("fused.ply", "fused.ply.vis", "mesh.ply", "params.json", "timings.json", "report.json", "report.html",
                 "logs/reconstruct.log", "workspace/sparse/images.bin", "workspace/stereo/patch-match.cfg"):
        assert (f / name).is_file(), name
    # the fused cloud in COLMAP's format, its .vis beside it
    props = list(read_ply(f / "fused.ply")["vertex"])
    assert props == ["x", "y", "z", "nx", "ny", "nz", "red", "green", "blue"]
    cloud = read_fused(f / "fused.ply")
    assert len(cloud) == frame["quality"]["fused_points"]
    import pycolmap

    rec = pycolmap.Reconstruction(str(f / "workspace" / "sparse"))
    assert {im.name.split("/")[0] for im in rec.images.values()} == {"frame_000"}
    html = (f / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 9  # 4 depth maps, 4 coverage pictures, point spacing
    report = json.loads((f / "report.json").read_text())
    assert report["mesh"]["topology"]["manifold"] and "ground_truth" not in report
    params = json.loads((f / "params.json").read_text())
    assert params["options"]["patchmatch"]["max_image_size"] == SIZE and params["matchers"] == ["patchmatch"]
    assert set(json.loads((f / "timings.json").read_text())["stages"]) == set(STAGES) - {"seedgrow", "carve"}  # carve runs only when named
    _no_temporaries(out)


def test_rerun_skips_every_unchanged_stage(built, small_capture):
    out, _ = built
    before = _snapshot(out / "frame_000")
    result = reconstruct(small_capture, out, OPTIONS)
    assert not any(t["ran"] for t in result.frames[0].timings["stages"].values())
    after = _snapshot(out / "frame_000")
    changed = {k for k in before if before[k] != after.get(k)}
    assert changed <= {"timings.json", "params.json", "logs/reconstruct.log", "stages/digests.json"}, changed


@pytest.fixture
def copy(built, tmp_path):
    return shutil.copytree(built[0], tmp_path / "out", symlinks=True)


def test_changed_parameters_rerun_only_the_stages_after_them(copy, small_capture):
    options = replace(OPTIONS, meshing=replace(OPTIONS.meshing, depth=8))  # the spacing alone gives 6
    result = reconstruct(small_capture, copy, options)
    ran = {n for n, t in result.frames[0].timings["stages"].items() if t["ran"]}
    assert ran == {"mesh", "report"}
    assert json.loads((copy / "frame_000" / "stages" / "mesh.json").read_text())["stats"]["poisson_depth"] == 8


def test_force_redoes_stages_and_identical_results_let_later_ones_skip(copy, small_capture):
    mesh = (copy / "frame_000" / "mesh.ply").read_bytes()
    result = reconstruct(small_capture, copy, replace(OPTIONS, force=("fusion", "mesh")))
    ran = {n for n, t in result.frames[0].timings["stages"].items() if t["ran"]}
    # fusion and meshing are deterministic: cleanup and report see unchanged inputs
    assert ran == {"fusion", "mesh"}
    assert (copy / "frame_000" / "mesh.ply").read_bytes() == mesh


def test_a_changed_output_is_redone(copy, small_capture):
    (copy / "frame_000" / "mesh.ply").write_bytes(b"broken")
    result = reconstruct(small_capture, copy, OPTIONS)
    assert result.frames[0].timings["stages"]["mesh"]["ran"]
    assert read_ply(copy / "frame_000" / "mesh.ply")["face"]["vertex_indices"].shape[1] == 3


def test_an_interrupted_stage_leaves_nothing_half_written(copy, small_capture, monkeypatch):
    import colmap_bridge.fusion.cleanup as cleanup

    f = copy / "frame_000"
    fused_before = (f / "fused.ply").read_bytes()
    real = cleanup.plane_normals

    def interrupted(*args, **kwargs):
        real(*args, **kwargs)
        raise KeyboardInterrupt  # Ctrl-C in the middle of the stage

    monkeypatch.setattr(cleanup, "plane_normals", interrupted)
    with pytest.raises(KeyboardInterrupt):
        reconstruct(small_capture, copy, replace(OPTIONS, force=("cleanup",)))
    _no_temporaries(copy)
    assert (f / "fused.ply").read_bytes() == fused_before  # the previous complete file, not a partial one
    assert json.loads((f / "stages" / "cleanup.json").read_text())["status"] == "running"
    monkeypatch.setattr(cleanup, "plane_normals", real)
    result = reconstruct(small_capture, copy, OPTIONS)
    ran = {n for n, t in result.frames[0].timings["stages"].items() if t["ran"]}
    assert ran == {"cleanup"}  # not trusted after the interruption; same result, so mesh and report skip


def test_cancel_during_fusion_of_a_first_run(copy, small_capture):
    f = copy / "frame_000"
    for p in ("workspace/fused.ply", "workspace/fused.ply.vis", "stages/fusion.json", "fused.ply", "fused.ply.vis",
              "stages/cleanup.json"):
        (f / p).unlink()  # as if the run before had stopped after matching
    token = CancelToken()

    def log(message):
        if message.endswith("fusion: running"):
            token.cancel()

    with pytest.raises(Cancelled):
        reconstruct(small_capture, copy, OPTIONS, cancel=token, log=log)
    _no_temporaries(copy)
    assert not (f / "workspace" / "fused.ply").exists() and not (f / "fused.ply").exists()
    result = reconstruct(small_capture, copy, OPTIONS)
    ran = {n for n, t in result.frames[0].timings["stages"].items() if t["ran"]}
    assert {"import", "patchmatch"}.isdisjoint(ran) and {"fusion", "cleanup"} <= ran


@pytest.fixture
def fake_seedgrow(monkeypatch):
    """The registry's seed-and-grow entry, writing stand-in maps (cheap) instead of matching."""
    from colmap_bridge.mvs import registry

    calls = []

    def run(workspace, options, *, resume, progress, cancel):
        calls.append(workspace)
        write_standin_maps(Path(workspace), ellipsoid_truth(Ellipsoid()), StandIn(noise_mm=0.15))
        return {}

    entry = replace(registry.MATCHERS["seedgrow"], run=run, extra_outputs=lambda ws: [])
    monkeypatch.setitem(registry.MATCHERS, "seedgrow", entry)
    return calls


def test_two_matchers_through_the_pipeline(copy, small_capture, fake_seedgrow):
    result = reconstruct(small_capture, copy, replace(OPTIONS, matchers=None))
    ran = {n for n, t in result.frames[0].timings["stages"].items() if t["ran"]}
    assert {"import", "patchmatch"}.isdisjoint(ran) and {"seedgrow", "fusion", "mesh"} <= ran and fake_seedgrow
    doc = json.loads((copy / "manifest.json").read_text())
    assert doc["matchers"] == ["patchmatch", "seedgrow"]
    stats = json.loads((copy / "frame_000" / "stages" / "fusion.json").read_text())["stats"]
    assert stats["points_with_both"] > 0
    html = (copy / "frame_000" / "report.html").read_text()
    assert "depth seedgrow" in html and "depth patchmatch" in html


def test_ground_truth_scores_in_the_report(copy, small_capture, tmp_path):
    from colmap_bridge import load_capture
    from colmap_bridge.evaluate.raster import visible_faces
    from colmap_bridge.meshio import write_ply

    v, f = ellipsoid_mesh(Ellipsoid(), 60, 120)
    views = np.sum([visible_faces(c, v, f) for c in load_capture(small_capture).rig.stereo_cameras], axis=0)
    gt = write_ply(tmp_path / "gt.ply", v, f, face_props={"stereo_views": views.astype(np.uint8)})
    options = replace(OPTIONS, gt=gt, report=replace(OPTIONS.report, sample_spacing_mm=0.5, cloud_tolerance_mm=2.0,
                                                     mesh_tolerance_mm=2.0))
    result = reconstruct(small_capture, copy, options)
    assert {n for n, t in result.frames[0].timings["stages"].items() if t["ran"]} == {"report"}
    q = result.frames[0].quality
    # a coarse ground-truth mesh (60 x 120 facets, up to 0.5 mm from the ellipsoid) at a quarter resolution,
    # PatchMatch only: measured accuracy 0.12 mm, completeness 83.8 % and fused F1 87.3 % within 2 mm
    assert q["mesh_accuracy_mm"] < 0.6 and q["mesh_completeness_pct"] > 78 and q["fused_f1_pct"] > 82, q
    assert "mesh error against ground truth" in (copy / "frame_000" / "report.html").read_text()


def test_cli_reconstruct(copy, small_capture, capsys):
    code = main(["reconstruct", str(small_capture), "-o", str(copy), "--matchers", "patchmatch", "--max-image-size",
                 str(SIZE), "--gt", "none", "-q"])
    out = capsys.readouterr().out
    assert code == 0 and "nothing (all stages unchanged)" in out and "manifold" in out


@pytest.mark.parametrize("argv, needle", [
    (["--matchers", "patchmach"], "patchmach"),
    (["--force", "fusoin"], "fusoin"),
    (["--gt", "/nonexistent/gt.ply"], "gt.ply"),
])
def test_cli_bad_input_exits_2_with_one_line(small_capture, tmp_path, capsys, argv, needle):
    code = main(["reconstruct", str(small_capture), "-o", str(tmp_path / "out"), "-q"] + argv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and needle in err and "Traceback" not in err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").rglob("*.ply"))


def test_cli_missing_capture_and_bad_options_fail_before_any_work(tmp_path, capsys, small_capture):
    assert main(["reconstruct", str(tmp_path / "nothing"), "-o", str(tmp_path / "o"), "-q"]) == 2
    assert "nothing" in capsys.readouterr().err
    for options, field in ((replace(OPTIONS, matchers=("seedgrow", "seedgrow")), "matchers"),
                           (replace(OPTIONS, max_image_size=-1), "max_image_size"),
                           (replace(OPTIONS, meshing=replace(OPTIONS.meshing, min_part_share=2.0)),
                            "meshing.min_part_share"),
                           (replace(OPTIONS, force=("fusoin",)), "force")):
        with pytest.raises(OptionsError, match=f"field '{field}'"):
            reconstruct(small_capture, tmp_path / "o", options)
    assert not (tmp_path / "o").exists()


def test_cli_ctrl_c_exits_130(copy, small_capture, capsys, monkeypatch):
    import colmap_bridge.pipeline.frame as frame

    real = frame.mesh_cloud

    def ctrl_c(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # the handler only flags the token ...
        return real(*args, **kwargs)  # ... so the stage finishes and the next check stops the run

    monkeypatch.setattr(frame, "mesh_cloud", ctrl_c)
    code = main(["reconstruct", str(small_capture), "-o", str(copy), "--matchers", "patchmatch", "--max-image-size",
                 str(SIZE), "--gt", "none", "-q", "--force", "mesh"])
    assert code == 130 and "cancelled" in capsys.readouterr().err
    _no_temporaries(copy)


def test_one_frame_through_the_per_frame_seam_writes_no_manifest(copy, small_capture):
    from colmap_bridge.pipeline.run import reconstruct_frame

    manifest = (copy / "manifest.json").read_bytes()
    params = (copy / "frame_000" / "params.json").read_bytes()
    result = reconstruct_frame(small_capture, copy, "000", OPTIONS)
    assert result.key == "000" and not any(t["ran"] for t in result.timings["stages"].values())
    assert (copy / "manifest.json").read_bytes() == manifest
    # params.json records what made the frame, not which frames the run chose
    assert (copy / "frame_000" / "params.json").read_bytes() == params
