"""`python -m blender_addon import ...`: the batch path with the bpy module, in its own process."""
import subprocess
import sys

import pytest

pytest.importorskip("bpy")

from tests.fixtures import addon_support  # noqa: E402


def run(*args):
    return subprocess.run([sys.executable, "-m", "blender_addon", *map(str, args)], capture_output=True, text=True,
                          cwd=addon_support.REPO, timeout=300)


def test_python_m_import_writes_a_blend_with_the_cameras(tmp_path):
    blend = tmp_path / "scene.blend"
    done = run("import", addon_support.sample_output(), "-o", blend, "--no-points")
    assert done.returncode == 0, done.stderr
    assert "6 cameras, 0 point clouds, 1 meshes" in done.stdout
    check = subprocess.run([sys.executable, "-c", (
        "import bpy, sys\n"
        f"bpy.ops.wm.open_mainfile(filepath={str(blend)!r})\n"
        "print(sorted(o.name for o in bpy.data.objects if o.type == 'CAMERA'))\n"
        "print(sorted(o.type for o in bpy.data.objects if o.type != 'CAMERA' and o.type != 'EMPTY'))\n")],
        capture_output=True, text=True, timeout=120)
    assert "['1A', '1B', '1C', '2A', '2B', '2C']" in check.stdout and "['MESH']" in check.stdout


def test_python_m_bad_input_exits_2_with_one_line(tmp_path):
    done = run("import", tmp_path / "nothing", "-o", tmp_path / "scene.blend")
    assert done.returncode == 2
    assert "nothing" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "scene.blend").exists()
    usage = run("import")
    assert usage.returncode == 2 and "usage" in usage.stderr
