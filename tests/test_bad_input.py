"""Bad input: one line naming file and field, exit code 2, no traceback, nothing written."""
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from colmap_bridge.cli import main

from .conftest import tree_digest


def _edit_tka(cap: Path, name: str, fn):
    p = cap / "calib" / f"calib_{name}.tka"
    p.write_text(fn(p.read_text()))
    return p


def _drop_tag(tag):
    return lambda t: "\n".join(ln for ln in t.splitlines() if not ln.startswith(f"%{tag} ")) + "\n"


def _set_tag(tag, value):
    return lambda t: re.sub(rf"^%{tag} .*$", f"%{tag} {value}", t, flags=re.M)


def _scale_rotation_row(factor):
    def fn(t):
        lines = t.splitlines()
        lines[1] = " ".join(str(float(v) * factor) for v in lines[1].split())
        return "\n".join(lines) + "\n"
    return fn


def _second_frame(cap: Path):
    dst = cap / "frame_001"
    dst.mkdir()
    for p in (cap / "frame_000").iterdir():
        shutil.copy(p, dst / p.name.replace("_000", "_001"))
    return dst


CASES = {
    "empty file": (lambda c: _edit_tka(c, "1A", lambda t: ""), "calib_1A.tka", "empty"),
    "missing tag": (lambda c: _edit_tka(c, "1B", _drop_tag("f")), "calib_1B.tka", "'f'"),
    "non-numeric value": (lambda c: _edit_tka(c, "2A", _set_tag("a", "twelve")), "calib_2A.tka", "'a'"),
    "NaN": (lambda c: _edit_tka(c, "2B", _set_tag("K", "nan")), "calib_2B.tka", "'K'"),
    "non-orthonormal rotation": (lambda c: _edit_tka(c, "1C", _scale_rotation_row(1.05)), "calib_1C.tka", "'M'"),
    "reflected rotation": (lambda c: _edit_tka(c, "2C", _scale_rotation_row(-1.0)), "calib_2C.tka", "reflection"),
    "image size contradicts calibration": (lambda c: _edit_tka(c, "1A", _set_tag("is", "1280 1024")),
                                           "STEREO_1A_000.png", "'image size'"),
    "missing image for a camera": (lambda c: (c / "frame_000" / "STEREO_1B_000.png").unlink(), "camera 1B", "'frame 000'"),
    "duplicate camera": (lambda c: shutil.copy(c / "calib" / "calib_2A.tka", c / "calib" / "2A.tka"), "2A.tka",
                         "duplicate camera '2A'"),
    "unknown role": (lambda c: (c / "frame_000" / "STEREO_1A_000.png").rename(c / "frame_000" / "PROJECTOR_1A_000.png"),
                     "PROJECTOR_1A_000.png", "unknown role 'PROJECTOR'"),
    "frame with a camera missing": (lambda c: (_second_frame(c) / "TEXTURE_2C_001.png").unlink(), "camera 2C", "'frame 001'"),
    "image of an unknown camera": (lambda c: shutil.copy(c / "frame_000" / "STEREO_1A_000.png",
                                                         c / "frame_000" / "STEREO_3A_000.png"), "STEREO_3A_000.png", "3A"),
    "unknown tag": (lambda c: _edit_tka(c, "1A", lambda t: t + "%Q 1\n"), "calib_1A.tka", "'Q'"),
    "bad rig.toml": (lambda c: (c / "rig.toml").write_text('format = "colmap-bridge-rig"\nversion = 7\n'), "rig.toml", "'version'"),
    "missing capture": (lambda c: shutil.rmtree(c), "cap", "does not exist"),
}


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("command", ["import-rig", "validate-rig"])
def test_bad_input_is_one_clear_line_and_exit_2(case, command, small_capture, tmp_path, capsys):
    cap = shutil.copytree(small_capture, tmp_path / "cap")
    mutate, names, mentions = CASES[case]
    mutate(cap)
    before = tree_digest(cap) if cap.exists() else None
    out = tmp_path / "ws"
    argv = [command, str(cap)] + (["-o", str(out), "-q"] if command == "import-rig" else [])
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, err
    assert err.startswith("error: ") and names in err and mentions in err, err
    assert "Traceback" not in err
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == (["cap"] if before else [])
    if before:
        assert tree_digest(cap) == before


def test_exit_code_and_stderr_of_the_real_process(small_capture, tmp_path):
    cap = shutil.copytree(small_capture, tmp_path / "cap")
    (cap / "calib" / "calib_1A.tka").write_text("")
    proc = subprocess.run([sys.executable, "-m", "colmap_bridge", "import-rig", str(cap), "-o", str(tmp_path / "ws")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"error: {cap / 'calib' / 'calib_1A.tka'}: file is empty"]
    assert not (tmp_path / "ws").exists()


def test_validate_rig_exits_1_when_the_report_has_errors(small_capture, tmp_path, capsys):
    cap = shutil.copytree(small_capture, tmp_path / "cap")
    # point camera 1B the other way: a readable but wrong rig
    text = (cap / "calib" / "calib_1B.tka").read_text().splitlines()
    for i in (1, 3):  # flip x and z rows: still a proper rotation, now looking away
        text[i] = " ".join(str(-float(v)) for v in text[i].split())
    (cap / "calib" / "calib_1B.tka").write_text("\n".join(text) + "\n")
    assert main(["validate-rig", str(cap), "--json", str(tmp_path / "report.json")]) == 1
    assert "does not see the working volume" in capsys.readouterr().out
    assert (tmp_path / "report.json").is_file()
    assert main(["import-rig", str(cap), "-o", str(tmp_path / "ws"), "-q"]) == 2
    assert not (tmp_path / "ws").exists()


def test_help_and_version():
    for argv in (["--help"], ["import-rig", "--help"], ["validate-rig", "--help"], ["describe-rig", "--help"], ["--version"]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 0


def test_a_misnamed_image_in_a_frame_folder_is_an_error_but_other_folders_are_ignored(small_capture, tmp_path, capsys):
    import cv2
    import numpy as np

    cap = shutil.copytree(small_capture, tmp_path / "cap")
    (cap / "markers").mkdir()
    cv2.imwrite(str(cap / "markers" / "MARKERS_1A.png"), np.zeros((8, 8), np.uint8))
    assert main(["validate-rig", str(cap)]) == 0
    capsys.readouterr()
    cv2.imwrite(str(cap / "frame_000" / "holiday.png"), np.zeros((8, 8), np.uint8))
    assert main(["validate-rig", str(cap)]) == 2
    assert "holiday.png" in capsys.readouterr().err


def test_a_truncated_image_is_named_before_anything_is_written(small_capture, tmp_path, capsys):
    """Its header still gives the size, so only decoding it tells: without that check the frame would
    reach matching as an image with no features and fail far from the cause."""
    cap = shutil.copytree(small_capture, tmp_path / "cap")
    image = cap / "frame_000" / "STEREO_2A_000.png"
    image.write_bytes(image.read_bytes()[:300])
    assert main(["import-rig", str(cap), "-o", str(tmp_path / "ws"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "STEREO_2A_000.png" in err and "'image'" in err and "truncated" in err, err
    assert not (tmp_path / "ws").exists()
