"""samples/warm.py: ``make env`` compiles the kernels with one small reconstruction of the sample (the
run itself is the pipeline's, tested elsewhere; here only what it is asked to do, and the Makefile's wiring)."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

import colmap_bridge.pipeline as pipeline
from colmap_bridge.mvs.patchmatch import CpuPatchMatch, PatchMatchOptions
from samples import warm

REPO = Path(__file__).resolve().parents[1]


def test_warm_runs_the_whole_pipeline_small_with_ground_truth(monkeypatch):
    calls = []

    def fake(capture, out, options, **kw):
        calls.append((Path(capture), Path(out), options))
        assert Path(out).parent.is_dir()  # a temporary folder, removed afterwards

    monkeypatch.setattr(pipeline, "reconstruct", fake)
    warm.warm()
    ((capture, out, options),) = calls
    assert capture == REPO / "samples" / "face_rig"
    assert options.max_image_size == warm.WARM_IMAGE_SIZE < 1280
    assert options.matchers is None  # every default matcher, so every kernel the demo calls
    assert (Path(options.gt) / "frame_000" / "mesh.ply").is_file()  # the report's scoring kernels too
    assert not out.parent.exists()


def test_make_env_and_demo_warm_the_kernels_after_installing():
    text = (REPO / "Makefile").read_text()
    assert re.search(r"^env: \$\(WARM\)", text, re.M) and re.search(r"^demo: \$\(WARM\)", text, re.M)
    recipe = re.search(r"^\$\(WARM\): \$\(STAMP\).*\n\t(.*)\n", text, re.M)
    assert recipe and recipe.group(1) == "$(PY) -m samples.warm"


def test_full_size_sources_give_kernels_c_order_intrinsics(tmp_path):
    """COLMAP's full-size K is in Fortran order; stacked as it is, every kernel taking the sources'
    intrinsics compiled a second variant (A layout) on the first full-size image, which a small warm
    run never compiles."""
    from colmap_bridge import import_rig

    ws = tmp_path / "ws"
    import_rig(REPO / "samples" / "face_rig", ws)
    for size in (None, 320):
        pm = CpuPatchMatch(ws, PatchMatchOptions(max_image_size=size))
        name = next(iter(pm.config))
        Ks = pm._setup(name)[-1]
        assert Ks.flags.c_contiguous and Ks.dtype == np.float64
