"""Fuzzed real files: every reader either reads a mutated file or refuses it in one line naming it.

Bounded (fixed seed, a few dozen cases per file) to stay well inside CI; benchmarks/bench_fuzz.py
runs the same targets longer and prints what it found.
"""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import DATA, tree_digest
from .fixtures.fuzz_support import ERRORS, build_targets, fuzz

EXAMPLES = 40


@pytest.fixture(scope="module")
def targets(small_capture, small_workspace, tmp_path_factory):
    return {t.name: t for t in build_targets(tmp_path_factory.mktemp("fuzz"), small_capture, small_workspace.workspace,
                                             DATA)}


NAMES = ["tsai", "tka", "krt", "rig.toml", "cameras.bin", "images.bin", "cameras.txt", "images.txt",
         "cameras.txt (bridge)", "images.txt (bridge)", "points3D.bin (add-on)", "cameras.bin (bridge)", "images.bin (bridge)", "points3D.bin (bridge)", "depth map",
         "depth map header", "normal map", "workspace.json", "manifest.json", "fused.ply (add-on)", "fused.ply (bridge)",
         "mesh.ply (add-on)", "mesh.ply (bridge)", "ascii mesh.ply (add-on)"]


@pytest.mark.parametrize("name", NAMES)
def test_mutated_files_are_read_or_refused_in_one_line(name, targets, tmp_path):
    found = fuzz(targets[name], tmp_path, max_examples=EXAMPLES)
    assert found.cases == EXAMPLES
    assert not found.found, found.found[:3]


def test_the_targets_are_the_real_files_and_read_as_they_are(targets, tmp_path):
    assert sorted(targets) == sorted(NAMES)
    for t in targets.values():
        t.read(t.file)  # unmutated: each reader accepts its file, so a refusal above is the mutation's doing


@pytest.mark.parametrize("cut", [0.3, 0.9])
def test_a_truncated_calibration_through_the_real_process(small_capture, tmp_path, cut):
    cap = shutil.copytree(small_capture, tmp_path / "cap")
    tka = cap / "calib" / "calib_2B.tka"
    text = tka.read_bytes()
    tka.write_bytes(text[:int(len(text) * cut)])
    before = tree_digest(cap)
    proc = subprocess.run([sys.executable, "-m", "colmap_bridge", "import-rig", str(cap), "-o", str(tmp_path / "ws")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {tka}") and "Traceback" not in proc.stderr, proc.stderr
    assert not (tmp_path / "ws").exists() and tree_digest(cap) == before


def test_a_mutated_ply_through_the_real_process(targets, tmp_path):
    mesh = tmp_path / "mesh.ply"
    data = targets["mesh.ply (bridge)"].file.read_bytes()
    mesh.write_bytes(data.replace(b"element vertex 40", b"element vertex 4000000000"))
    proc = subprocess.run([sys.executable, "-m", "colmap_bridge", "evaluate", str(mesh), "--all-ground-truth", "--gt",
                           str(targets["mesh.ply (bridge)"].file)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(mesh) in lines[0] and "Traceback" not in proc.stderr, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mesh.ply"]


@pytest.mark.parametrize("reader", ["bridge", "add-on"])
@pytest.mark.parametrize("file, offset", [("points3D.bin", 8 + 43), ("images.bin", None)])
def test_a_huge_nested_count_is_refused_before_pycolmap_loops_past_the_end(small_workspace, tmp_path, reader, file,
                                                                           offset):
    """What the fuzzing found: pycolmap trusts a point's track length (an image's 2D point count) and,
    given 10^12, reads past the file's end for hours. Both readers now walk the counts first."""
    import struct

    from blender_addon.io.colmap_model import read_views
    from colmap_bridge.workspace.dense import read_sparse_model

    model = shutil.copytree(small_workspace.workspace / "sparse", tmp_path / "sparse")
    data = bytearray((model / file).read_bytes())
    if offset is None:  # images.bin: the first image's 2D point count follows its NUL-terminated name
        offset = data.index(b"\0", 8 + 4 + 56 + 4) + 1
    data[offset:offset + 8] = struct.pack("<Q", 10**12)
    (model / file).write_bytes(bytes(data))
    before = tree_digest(model)
    with pytest.raises(ERRORS) as e:
        (read_sparse_model if reader == "bridge" else read_views)(model)
    assert str(model / file) in str(e.value) and "\n" not in str(e.value)
    assert tree_digest(model) == before


def test_a_hanging_reader_stops_the_run_with_its_traceback(tmp_path):
    """The per-case watchdog: a reader stuck in C code cannot be interrupted from Python, so the
    process ends, printing where it was, instead of holding CI for ever."""
    script = ("import time, pathlib\nfrom tests.fixtures import fuzz_support as f\nf.CASE_TIMEOUT_S = 1\n"
              f"p = pathlib.Path({str(tmp_path)!r}) / 'a' / 'x.txt'\np.parent.mkdir()\np.write_text('1')\n"
              "f.run_case(f.Target('stuck', p, lambda q: time.sleep(30)), p.parent.parent / 'w', 'none', b'1')\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60,
                          cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode != 0 and "Timeout" in proc.stderr and "<lambda>" in proc.stderr, proc.stderr


@pytest.mark.parametrize("kind", ["bin", "txt"])
def test_an_image_name_that_is_not_utf8_is_refused_by_both_readers(small_workspace, tmp_path, kind):
    """What the fuzzing found: pycolmap reads such a name and fails only when Python asks for it
    (a UnicodeDecodeError deep in the add-on's import)."""
    import pycolmap

    from blender_addon.io.colmap_model import read_views
    from colmap_bridge.workspace.dense import read_sparse_model

    model = tmp_path / "sparse"
    if kind == "bin":
        model = shutil.copytree(small_workspace.workspace / "sparse", model)
    else:
        model.mkdir()
        pycolmap.Reconstruction(str(small_workspace.workspace / "sparse")).write_text(str(model))
    images = model / f"images.{kind}"
    data = images.read_bytes()
    name = b"frame_000/STEREO_1A_000.png"
    images.write_bytes(data.replace(name, name.replace(b"1A", b"\xe41"), 1))
    for read in (read_sparse_model, read_views):
        with pytest.raises(ERRORS) as e:
            read(model)
        assert str(images) in str(e.value) and "not UTF-8" in str(e.value), str(e.value)
