"""Fuzzed real files: every reader either reads a mutated file or refuses it in one line naming it.

Bounded (fixed seed, a few dozen cases per file) to stay well inside CI; benchmarks/bench_fuzz.py
runs the same targets longer and prints what it found.
"""
import shutil
import subprocess
import sys

import pytest

from .conftest import DATA, tree_digest
from .fuzz_support import build_targets, fuzz

EXAMPLES = 40


@pytest.fixture(scope="module")
def targets(small_capture, small_workspace, tmp_path_factory):
    return {t.name: t for t in build_targets(tmp_path_factory.mktemp("fuzz"), small_capture, small_workspace.workspace,
                                             DATA)}


NAMES = ["tsai", "tka", "krt", "rig.toml", "cameras.bin", "images.bin", "cameras.txt", "images.txt", "depth map",
         "normal map", "workspace.json", "manifest.json", "fused.ply (add-on)", "fused.ply (bridge)",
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
