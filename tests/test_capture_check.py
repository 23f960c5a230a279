"""The capture check: every kind of bad capture is named by its file before any work, one line each."""
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from colmap_bridge.cli import main
from colmap_bridge.errors import OptionsError
from colmap_bridge.pipeline import ReconstructOptions
from colmap_bridge.pipeline.preflight import check_stage_needs
from colmap_bridge.pipeline.resources import check_memory, frame_memory
from colmap_bridge.rig import CaptureOptions, load_capture
from colmap_bridge.rig.capture_check import MissingPolicy, container_problem, inspect_image

from .conftest import tree_digest


@pytest.fixture
def cap(small_capture, tmp_path):
    return shutil.copytree(small_capture, tmp_path / "cap")


def _second_frame(cap: Path) -> Path:
    dst = cap / "frame_001"
    dst.mkdir()
    for p in (cap / "frame_000").iterdir():
        shutil.copy(p, dst / p.name.replace("_000", "_001"))
    return dst


def _errors(capsys) -> list[str]:
    err = capsys.readouterr().err.strip().splitlines()
    assert all(line.startswith("error: ") for line in err) and "Traceback" not in "\n".join(err), err
    return err


def _fails(argv, capsys, *names) -> list[str]:
    assert main(argv) == 2
    err = _errors(capsys)
    for name in names:
        assert any(name in line for line in err), (name, err)
    return err


def test_a_truncated_png_is_named_and_libpng_stays_quiet(cap, capfd):
    image = cap / "frame_000" / "STEREO_2B_000.png"
    image.write_bytes(image.read_bytes()[:5000])
    before = tree_digest(cap)
    assert main(["validate-rig", str(cap)]) == 2
    out, err = capfd.readouterr()  # capfd: what C code writes to fd 2 is seen here too
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {image}: field 'image': PNG chunk 'IDAT' at byte "), lines
    assert lines[0].endswith("(file truncated)") and "rig OK" not in out
    assert tree_digest(cap) == before


def _with_garbage_pixels(data: bytes) -> bytes:
    """The PNG with its IDAT payload replaced by noise under a correct CRC: only the decoder can tell."""
    import struct
    import zlib

    pos, out = 8, bytearray(data[:8])
    while pos < len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if kind == b"IDAT":
            body = bytes(np.random.default_rng(1).integers(0, 256, length, dtype=np.uint8))
        out += struct.pack(">I4s", length, kind) + body + struct.pack(">I", zlib.crc32(kind + body))
        pos += 12 + length
    return bytes(out)


def test_the_decoder_is_the_last_word_and_its_noise_never_reaches_the_terminal(cap, capfd):
    image = cap / "frame_000" / "STEREO_1B_000.png"
    image.write_bytes(_with_garbage_pixels(image.read_bytes()))
    assert container_problem(image.read_bytes()) is None
    assert main(["validate-rig", str(cap)]) == 2
    out, err = capfd.readouterr()
    assert err.strip().splitlines() == [f"error: {image}: field 'image': cannot be decoded (damaged or truncated "
                                        f"image file)"], err
    assert "libpng" not in out + err


def test_reconstruct_stops_at_second_zero_and_writes_nothing(cap, tmp_path):
    """The issue's case, through the real process: only our line on stderr, no output folder."""
    image = cap / "frame_000" / "STEREO_2B_000.png"
    image.write_bytes(image.read_bytes()[:5000])
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "colmap_bridge", "reconstruct", str(cap), "-o", str(out), "-q"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(image) in lines[0] and "truncated" in lines[0], lines
    assert not out.exists()


def test_a_flipped_byte_inside_the_pixels_is_caught_by_the_chunk_crc(cap, capsys):
    image = cap / "frame_000" / "STEREO_1A_000.png"
    data = bytearray(image.read_bytes())
    data[len(data) // 2] ^= 0x40
    image.write_bytes(bytes(data))
    err = _fails(["import-rig", str(cap), "-o", str(cap.parent / "ws"), "-q"], capsys, "STEREO_1A_000.png")
    assert "CRC" in err[0] and "'image'" in err[0]
    assert not (cap.parent / "ws").exists()


def test_every_bad_image_is_its_own_line(cap, capsys):
    second = _second_frame(cap)
    bad = [cap / "frame_000" / "STEREO_1B_000.png", second / "TEXTURE_2C_001.png", second / "STEREO_2A_001.png"]
    for p in bad:
        p.write_bytes(p.read_bytes()[:1000])
    err = _fails(["validate-rig", str(cap)], capsys, *(p.name for p in bad))
    assert len(err) == 3


def test_an_image_of_the_wrong_size_is_named(cap, capsys):
    image = cap / "frame_000" / "STEREO_2A_000.png"
    cv2.imwrite(str(image), np.zeros((256, 320), np.uint8))
    err = _fails(["validate-rig", str(cap)], capsys, "STEREO_2A_000.png")
    assert len(err) == 1 and "'image size'" in err[0] and "320x256" in err[0]


def test_a_header_that_lies_about_the_size_is_caught_by_decoding(cap, capsys):
    """load_capture reads sizes from headers; a decoder that disagrees is the final word."""
    image = cap / "frame_000" / "STEREO_2A_000.png"
    cv2.imwrite(str(image.with_suffix(".bmp")), cv2.resize(cv2.imread(str(image), -1), (320, 256)))
    image.unlink()
    data = bytearray(image.with_suffix(".bmp").read_bytes())
    data[18:26] = np.array([640, 512], "<i4").tobytes()  # header now says 640x512, pixel array is 320x256
    image.with_suffix(".bmp").write_bytes(bytes(data))
    err = _fails(["validate-rig", str(cap)], capsys, "STEREO_2A_000.bmp")
    assert len(err) == 1 and "truncated" in err[0]


def test_missing_cameras_fail_with_the_whole_list(cap, capsys):
    second = _second_frame(cap)
    (cap / "frame_000" / "STEREO_1B_000.png").unlink()
    (second / "TEXTURE_2C_001.png").unlink()
    err = _fails(["validate-rig", str(cap)], capsys, "camera 1B", "camera 2C")
    assert len(err) == 2
    assert str(cap / "frame_000") in err[0] and "'frame 000'" in err[0] and "STEREO_1B_000.png" in err[0]
    assert str(second) in err[1] and "'frame 001'" in err[1] and "--missing" in err[1]


def test_missing_skip_frame_leaves_out_the_frame_and_says_so(cap, capsys):
    second = _second_frame(cap)
    (second / "TEXTURE_2C_001.png").unlink()
    assert main(["validate-rig", str(cap), "--missing", "skip-frame"]) == 0
    out = capsys.readouterr().out
    assert "frame 001 left out (--missing skip-frame): no image of camera 2C" in out
    assert "6 image(s) in 1 frame(s)" in out


def test_missing_skip_camera_leaves_out_the_camera_and_its_pair(cap, capsys):
    second = _second_frame(cap)
    (second / "STEREO_1B_001.png").unlink()
    capture = load_capture(cap, CaptureOptions(missing=MissingPolicy.SKIP_CAMERA))
    assert "1B" not in capture.rig.names and [(p.reference, p.source) for p in capture.rig.pairs] == [("2A", "2B")]
    assert all("1B" not in f.images for f in capture.frames) and len(capture.frames) == 2
    assert main(["validate-rig", str(cap), "--missing", "skip-camera"]) == 0
    assert "camera 1B left out (--missing skip-camera): no image in frame 001" in capsys.readouterr().out


def test_a_policy_that_leaves_nothing_is_an_error(cap, capsys):
    (cap / "frame_000" / "STEREO_1A_000.png").unlink()
    err = _fails(["validate-rig", str(cap), "--missing", "skip-frame"], capsys, "camera 1A")
    assert "leaves nothing" in err[0]


def test_a_duplicate_camera_in_a_frame_is_named(cap, capsys):
    src = cap / "frame_000" / "STEREO_1A_000.png"
    cv2.imwrite(str(src.with_suffix(".bmp")), cv2.imread(str(src), -1))
    err = _fails(["validate-rig", str(cap)], capsys, "STEREO_1A_000")
    assert len(err) == 1 and "second image of camera 1A" in err[0]


def test_colour_for_a_grey_camera_is_converted_and_said(cap, capsys):
    image = cap / "frame_000" / "STEREO_1A_000.png"
    cv2.imwrite(str(image), cv2.cvtColor(cv2.imread(str(image), -1), cv2.COLOR_GRAY2BGR))
    assert main(["validate-rig", str(cap)]) == 0
    out = capsys.readouterr().out
    assert "camera 1A: 1 colour image(s) for a grey (stereo) camera, converted to grey for matching" in out
    assert "camera 1C" not in out  # a colour texture camera is what it should be


def test_16_bit_images_are_accepted_and_said_but_float_ones_refused(cap, capsys):
    image = cap / "frame_000" / "STEREO_2A_000.png"
    cv2.imwrite(str(image), cv2.imread(str(image), -1).astype(np.uint16) * 257)
    assert main(["validate-rig", str(cap)]) == 0
    assert "camera 2A: 1 16-bit image(s), read as 8-bit for matching" in capsys.readouterr().out
    other = cap / "frame_000" / "STEREO_2B_000.png"
    cv2.imwrite(str(other.with_suffix(".tiff")), cv2.imread(str(other), -1).astype(np.float32))
    other.unlink()
    err = _fails(["validate-rig", str(cap)], capsys, "STEREO_2B_000.tiff")
    assert len(err) == 1 and "float32" in err[0] and "8-bit and 16-bit" in err[0]


def test_the_rig_report_lists_the_check(cap, tmp_path, capsys):
    import json

    assert main(["validate-rig", str(cap), "--json", str(tmp_path / "r.json")]) == 0
    findings = json.loads((tmp_path / "r.json").read_text())["findings"]
    assert findings[0] == {"level": "info", "subject": "capture",
                           "message": "6 image(s) in 1 frame(s) of 6 camera(s) decode whole and match their cameras"}


@pytest.mark.parametrize("ext", [".png", ".jpg", ".bmp"])
def test_container_checks_catch_every_cut(ext):
    img = (np.random.default_rng(0).random((40, 50, 3)) * 255).astype(np.uint8)
    data = cv2.imencode(ext, img)[1].tobytes()
    assert container_problem(data) is None
    for cut in (len(data) - 1, len(data) // 2, 60):
        assert "truncated" in container_problem(data[:cut]), (ext, cut)


def test_inspect_image_reports_layouts(tmp_path):
    p = tmp_path / "two.png"
    cv2.imwrite(str(p), np.zeros((4, 4, 3), np.uint8))
    assert inspect_image(p).channels == 3
    p.write_bytes(b"")
    assert inspect_image(p) == "file is empty"
    p.write_bytes(b"not an image at all")
    assert "cannot be decoded" in inspect_image(p)


def test_seedgrow_without_pairs_is_refused_up_front(small_capture):
    cap = load_capture(small_capture)
    cap.rig.pairs = []
    with pytest.raises(OptionsError) as e:
        check_stage_needs(cap, ("patchmatch", "seedgrow"))
    assert "--matchers patchmatch" in str(e.value) and "1A, 1B, 2A, 2B" in str(e.value)
    check_stage_needs(cap, ("patchmatch",))


def test_memory_is_refused_up_front_with_the_estimate(small_capture):
    cap = load_capture(small_capture)
    matchers = ("patchmatch", "seedgrow")
    full = frame_memory(cap, ReconstructOptions(), matchers)
    small = frame_memory(cap, ReconstructOptions(max_image_size=320), matchers)
    assert all(small[k] < full[k] for k in full)
    # 4 stereo images of 640x512 with 3 sources each: views and per-source planes dominate PatchMatch
    px = 640 * 512
    assert full["patchmatch"] - 600 * 2**20 == pytest.approx(8 * 4 * px * 1.25 + px * (38 * 3 + 160))
    per_frame = max(full.values())
    check_memory(cap, ReconstructOptions(), matchers, workers=2, available=int(2 * per_frame) + 1)
    with pytest.raises(OptionsError) as e:
        check_memory(cap, ReconstructOptions(), matchers, workers=2, available=int(per_frame))
    msg = str(e.value)
    assert "x 2 worker(s)" in msg and "GiB" in msg and "--max-image-size" in msg and "--workers" in msg


def test_a_frame_that_fails_before_any_stage_finished_leaves_no_folder(small_capture, tmp_path, monkeypatch):
    from colmap_bridge.errors import WorkspaceError
    from colmap_bridge.pipeline import frame, reconstruct

    def fail(*a, **k):
        raise WorkspaceError("stand-in failure inside the import stage")

    monkeypatch.setattr(frame, "_import", fail)
    out = tmp_path / "out"
    with pytest.raises(WorkspaceError):
        reconstruct(small_capture, out, ReconstructOptions(gt=None))
    assert not out.exists()
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(WorkspaceError):
        reconstruct(small_capture, out, ReconstructOptions(gt=None))
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


def test_batch_checks_the_capture_before_a_cluster_starts(cap, tmp_path, capfd):
    image = cap / "frame_000" / "STEREO_2B_000.png"
    image.write_bytes(image.read_bytes()[:5000])
    out = tmp_path / "out"
    assert main(["batch", str(cap), "-o", str(out), "-q"]) == 2
    _, err = capfd.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {image}: field 'image': ") and "truncated" in lines[0], err
    assert "libpng" not in err and not out.exists()


def test_a_truncated_jpeg_is_named_and_libjpeg_stays_quiet(cap, capfd):
    """A JPEG's size comes from decoding it (load_capture), which libjpeg does with a warning on fd 2."""
    png = cap / "frame_000" / "STEREO_1A_000.png"
    jpg = png.with_suffix(".jpg")
    cv2.imwrite(str(jpg), cv2.imread(str(png), -1))
    png.unlink()
    jpg.write_bytes(jpg.read_bytes()[:len(jpg.read_bytes()) // 2])
    assert main(["validate-rig", str(cap)]) == 2
    _, err = capfd.readouterr()
    assert err.strip().splitlines() == [f"error: {jpg}: field 'image': JPEG has no end-of-image marker (file "
                                        f"truncated)"], err


def test_skip_camera_gives_a_run_of_one_frame_the_rig_of_the_whole_run(cap):
    """A batch task and a frame's import load one frame; the camera left out must be left out there too."""
    second = _second_frame(cap)
    (second / "STEREO_1B_001.png").unlink()
    one = load_capture(cap, CaptureOptions(frames=("000",), missing=MissingPolicy.SKIP_CAMERA))
    assert "1B" not in one.rig.names and "1B" not in one.frames[0].images
    assert one.check_notes == ["camera 1B left out (--missing skip-camera): no image in frame 001"]
    # under "fail", choosing the frames that are whole is the way round a broken one
    assert len(load_capture(cap, CaptureOptions(frames=("000",))).frames[0].images) == 6


def test_import_takes_16_bit_and_colour_images_for_grey_cameras_and_says_so(cap, tmp_path, capfd):
    """Through COLMAP: the converted images still give a model with sparse points."""
    deep = cap / "frame_000" / "STEREO_2A_000.png"
    cv2.imwrite(str(deep), cv2.imread(str(deep), -1).astype(np.uint16) * 257)
    colour = cap / "frame_000" / "STEREO_1B_000.png"
    cv2.imwrite(str(colour), cv2.cvtColor(cv2.imread(str(colour), -1), cv2.COLOR_GRAY2BGR))
    ws = tmp_path / "ws"
    assert main(["import-rig", str(cap), "-o", str(ws), "-q"]) == 0
    out, err = capfd.readouterr()
    assert err.strip() == "", err  # neither our words nor any decoder's: the images are fine
    assert "note: camera 2A: 1 16-bit image(s), read as 8-bit for matching" in out
    assert "note: camera 1B: 1 colour image(s) for a grey (stereo) camera, converted to grey for matching" in out
    points = int(out.split(" sparse points")[0].split()[-1])
    assert points > 100, out
    report = (ws / "rig_report.txt").read_text()
    assert "decode whole" in report and "camera 2A: 1 16-bit image(s)" in report
    from colmap_bridge.workspace.images import read_grey

    undistorted = read_grey(next((ws / "images").rglob("STEREO_2A_000.png")))
    assert undistorted.dtype == np.uint8 and undistorted.std() > 5  # the grey levels came through, not a blank


def test_a_ring_of_colour_cameras_is_one_note(capsys):
    """dinoSparseRing: 16 colour images, every camera stereo by default."""
    from .conftest import MIDDLEBURY

    assert main(["validate-rig", str(MIDDLEBURY)]) in (0, 1)
    notes = [line for line in capsys.readouterr().out.splitlines() if "converted to grey" in line]
    assert len(notes) == 1 and "cameras dinoSR0001, dinoSR0002" in notes[0] and "and 10 more: 16 colour" in notes[0]


def test_carving_memory_is_estimated_and_bounds_the_grid_it_carves(small_capture, small_workspace, tmp_path):
    """Carving's grid is the hull's box over its voxel: the estimate's bound on it holds on the real
    hull of the small capture, and the estimate grows with the voxels and the images."""
    from dataclasses import replace

    from colmap_bridge.pipeline import resources
    from colmap_bridge.volume import CarveOptions, HullOptions
    from colmap_bridge.volume.cameras import pixel_footprint_mm
    from colmap_bridge.volume.workspace import pinhole, workspace_hull
    from colmap_bridge.workspace import DenseWorkspace

    cap = load_capture(small_capture)
    size = 320
    options = ReconstructOptions(max_image_size=size)
    need = frame_memory(cap, options, ("patchmatch", "carve"))
    assert "carve" not in frame_memory(cap, options, ("patchmatch",))  # optional: only when named
    w, h = 320, 256
    bound = (w / 1.5) * (h / 1.5) * (w / 1.5)
    assert need["carve"] - 600 * 2**20 == pytest.approx(4 * bound + 20 * 4 * w * h + 44 * w * h)
    # the real grid: the hull of the capture's silhouettes, at carving's default voxel
    ws = DenseWorkspace(shutil.copytree(small_workspace.workspace, tmp_path / "ws"))
    hull, _ = workspace_hull(ws, options=HullOptions(voxel_mm=2.0))
    lo, hi = hull.bounds()
    cams = [pinhole(ws.matching_view(n, size)) for n in ws.stereo_images]
    voxel = 1.5 * pixel_footprint_mm(cams, 0.5 * (lo + hi))
    assert CarveOptions().voxel_mm is None  # the default the bound assumes
    grid = np.prod(np.ceil((hi - lo) / voxel) + 2)
    assert grid <= resources.carve_voxels(cap.rig.stereo_cameras, options)
    # a voxel given in mm, turned into footprints at the working volume (12 % deeper than the hull's
    # centre here): half the default voxel there is eight times the voxels
    footprint = resources._footprint_mm(cap.rig.stereo_cameras, size)
    assert 0.9 < footprint / (voxel / 1.5) < 1.25
    half = replace(options, carve=replace(options.carve, voxel_mm=0.75 * footprint))
    assert resources.carve_voxels(cap.rig.stereo_cameras, half) == pytest.approx(8 * bound)
    assert frame_memory(cap, half, ("carve",))["carve"] > need["carve"]
