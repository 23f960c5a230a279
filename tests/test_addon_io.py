"""The add-on's format code without Blender: model checks, manifest, PLY, camera maths, the bridge process."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from blender_addon.errors import ReconstructionError
from blender_addon.io import bridge_process, camera_math, colmap_files, ply
from blender_addon.io.colmap_model import read_views
from blender_addon.io.image_names import ImageName, parse_image_name
from blender_addon.io.manifest import read_manifest
from blender_addon.io.plan import detect, photo_source, plan_import
from blender_addon.io.workspace import read_workspace_info
from tests.fixtures import addon_support


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    return addon_support.synthetic_model(tmp_path_factory.mktemp("models"))


def test_addon_imports_without_bpy():
    code = ("import sys, blender_addon, blender_addon.io.plan, blender_addon.io.bridge_process, blender_addon.build;"
            "print('bpy' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=addon_support.REPO)
    assert done.stdout.strip() == "False", done.stderr


def test_zup_rotation_is_a_rotation_taking_up_to_z_and_the_view_to_y():
    rng = np.random.default_rng(3)
    for _ in range(20):
        up, forward = rng.normal(size=3), rng.normal(size=3)
        r = camera_math.zup_rotation(up, forward)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        np.testing.assert_allclose(r @ (up / np.linalg.norm(up)), [0, 0, 1], atol=1e-12)
        horizontal = r @ forward
        assert horizontal[0] == pytest.approx(0.0, abs=1e-12) and horizontal[1] > 0
    np.testing.assert_allclose(camera_math.zup_rotation([0, 0, 2.0]) @ [0, 0, 1], [0, 0, 1])


def test_up_from_cameras_is_the_rigs_image_up():
    # Three cameras around a subject, all upright (image y = world -Y), converging by +-30 degrees.
    rotations = []
    for angle in np.radians([-30, 0, 30]):
        c, s = np.cos(angle), np.sin(angle)
        rotations.append(np.array([[c, 0, -s], [0, -1, 0], [s, 0, c]]) @ np.diag([1, 1, 1]))
    np.testing.assert_allclose(camera_math.up_from_cameras(np.stack(rotations)), [0, 1, 0], atol=1e-12)


def test_blender_lens_and_image_plane_follow_the_pinhole_model():
    lens = camera_math.blender_lens(1000, 800, 1500.0, 1800.0, 420.5, 555.25)
    assert lens.lens / lens.sensor_width == pytest.approx(1500 / 1000)
    assert lens.pixel_aspect == (pytest.approx(1800 / 1500), 1.0)
    assert lens.shift_x == pytest.approx((500 - 420.5) / 1000)
    assert lens.shift_y == pytest.approx((555.25 - 400) / 1000 * 1500 / 1800)
    corners = camera_math.image_plane_corners(1000, 800, 1500.0, 1800.0, 420.5, 555.25, depth=700.0)
    cv = corners @ camera_math.CV_FROM_BLENDER_CAMERA  # back to x right, y down, z forward
    uv = np.stack([1500 * cv[:, 0] / cv[:, 2] + 420.5, 1800 * cv[:, 1] / cv[:, 2] + 555.25], 1)
    np.testing.assert_allclose(uv, [[0, 800], [1000, 800], [1000, 0], [0, 0]], atol=1e-9)
    with pytest.raises(ValueError, match="positive"):
        camera_math.blender_lens(0, 800, 1500.0, 1800.0, 1, 1)


def test_camera_matrix_turns_the_cv_camera_half_round_x():
    rotation, translation = np.eye(3), np.array([0.0, 0.0, 10.0])  # camera at world z=-10 looking +z
    m = camera_math.camera_matrix(rotation, translation, scale=0.5)
    np.testing.assert_allclose(m[:3, 3], [0, 0, -5])
    np.testing.assert_allclose(m[:3, 2], [0, 0, -1])  # Blender camera +z (backwards) = world -z
    np.testing.assert_allclose(m[:3, 1], [0, -1, 0])  # Blender up = CV -y


def test_valid_models_pass_both_formats(models):
    for kind, folder in models.items():
        summary = colmap_files.check_model(folder)
        assert summary.kind == kind and summary.camera_ids == {1, 2, 3}
        assert summary.image_names == {1: "cam_a.png", 2: "cam_b.png", 3: "cam_c.png"}


def test_binary_image_with_unknown_camera_is_named(models, tmp_path):
    folder = shutil.copytree(models["bin"], tmp_path / "m")
    data = bytearray((folder / "images.bin").read_bytes())
    data[8 + 4 + 56: 8 + 4 + 56 + 4] = (77).to_bytes(4, "little")  # first image's camera id
    (folder / "images.bin").write_bytes(bytes(data))
    with pytest.raises(ReconstructionError, match=r"images.bin: image 1 \(cam_a.png\) refers to camera 77"):
        colmap_files.check_model(folder)


def test_binary_trailing_bytes_and_text_faults_are_named(models, tmp_path):
    folder = shutil.copytree(models["bin"], tmp_path / "b")
    with open(folder / "cameras.bin", "ab") as fh:
        fh.write(b"\0" * 5)
    with pytest.raises(ReconstructionError, match="cameras.bin: corrupt: expected the file to end"):
        colmap_files.check_model(folder)

    text = shutil.copytree(models["txt"], tmp_path / "t")
    lines = (text / "cameras.txt").read_text().splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("1 "))
    lines[i] += " 0.1"
    (text / "cameras.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(ReconstructionError, match=rf"cameras.txt: line {i + 1}: camera 1 \(PINHOLE\) has 5 parameters, "
                                                  "expected 4"):
        colmap_files.check_model(text)
    with pytest.raises(ReconstructionError, match="no COLMAP model here"):
        colmap_files.check_model(tmp_path)


def _manifest(tmp_path: Path, **changes) -> Path:
    (tmp_path / "ws" / "sparse").mkdir(parents=True, exist_ok=True)
    data = {"format": "colmap-bridge-output", "version": 1, "units": "mm", "up": [0, 1, 0], "cameras": {},
            "pairs": [], "frames": [{"name": "000", "workspace": "ws", "fused": None, "mesh": None, "report": None}]}
    data.update(changes)
    path = tmp_path / "manifest.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("changes, message", [
    ({"format": "something"}, "field 'format': expected \"colmap-bridge-output\""),
    ({"version": 7}, "field 'version': expected 1"),
    ({"units": "inch"}, "field 'units'"),
    ({"up": [0, 0, 0]}, "field 'up': expected a non-zero vector"),
    ({"frames": [{"name": "000", "workspace": "/abs/ws"}]}, r"field 'frames\[0\].workspace': expected a path relative"),
    ({"frames": [{"name": "000", "workspace": "ws", "mesh": "missing.ply"}]}, r"frames\[0\].mesh': expected an existing"),
    ({"frames": [{"workspace": "ws"}]}, r"frames\[0\].name"),
])
def test_manifest_faults_name_the_field(tmp_path, changes, message):
    path = _manifest(tmp_path, **changes)
    with pytest.raises(ReconstructionError, match=message) as raised:
        read_manifest(path)
    assert str(raised.value).startswith(str(path))


def test_manifest_reads_frames_relative_to_itself(tmp_path):
    manifest = read_manifest(_manifest(tmp_path))
    assert manifest.frames[0].workspace == tmp_path / "ws" and manifest.up == (0.0, 1.0, 0.0)
    with pytest.raises(ReconstructionError, match="not readable as JSON"):
        (tmp_path / "manifest.json").write_text("{")
        read_manifest(tmp_path / "manifest.json")


def test_ply_points_binary_and_ascii(tmp_path):
    from colmap_bridge.meshio import write_ply

    xyz = np.random.default_rng(0).normal(size=(50, 3))
    rgb = np.random.default_rng(1).integers(0, 256, (50, 3)).astype(np.uint8)
    write_ply(tmp_path / "p.ply", xyz.astype("f4"), vertex_props={"red": rgb[:, 0], "green": rgb[:, 1],
                                                                "blue": rgb[:, 2]})
    got_xyz, got_rgb = ply.read_points(tmp_path / "p.ply")
    np.testing.assert_allclose(got_xyz, xyz, atol=1e-6)
    np.testing.assert_array_equal(got_rgb, rgb)
    lines = ["ply", "format ascii 1.0", "element vertex 50", "property float x", "property float y",
             "property float z", "property uchar red", "property uchar green", "property uchar blue", "end_header"]
    body = [f"{x} {y} {z} {r} {g} {b}" for (x, y, z), (r, g, b) in zip(xyz, rgb)]
    (tmp_path / "a.ply").write_text("\n".join(lines + body) + "\n")
    got_xyz, got_rgb = ply.read_points(tmp_path / "a.ply")
    np.testing.assert_allclose(got_xyz, xyz, atol=1e-6)
    np.testing.assert_array_equal(got_rgb, rgb)
    with pytest.raises(ReconstructionError, match="expected a 'face' element"):
        ply.check_mesh(tmp_path / "p.ply")
    (tmp_path / "x.ply").write_text("hello")
    with pytest.raises(ReconstructionError, match="x.ply: not a PLY file"):
        ply.check_points(tmp_path / "x.ply")


# Image names -> (camera, frame, role), as the bridge reads a capture (colmap_bridge/contract/image_names.py):
# ROLE_CAMERA_FRAME gives all three; otherwise the stem is the camera and the folder the frame.
IMAGE_NAMES = [
    ("frame_000/STEREO_1A_000.png", "1A", "000", "stereo"),
    ("frame_000/TEXTURE_1C_000.png", "1C", "000", "texture"),
    ("TEXTURE_2C_017.bmp", "2C", "017", "texture"),  # frames by number at the capture's top
    ("take_2/stereo_cam3_0004.jpg", "cam3", "0004", "stereo"),  # any case; the name's frame wins
    ("frame_000/cam01.png", "cam01", "frame_000", None),  # <camera>.<ext> in a frame folder
    ("left.png", "left", "", None),  # a stereo pair listed by a K/R/t file: frame unknown
    ("dinoSR0001.png", "dinoSR0001", "", None),  # a turntable image named by its K/R/t file
    ("MARKERS_1A_000.png", "MARKERS_1A_000", "", None),  # not a role: a plain name
    ("frame_000/STEREO_1A.png", "STEREO_1A", "frame_000", None),  # no frame number: a plain name
    ("frame_000/STEREO_cam-01_000.png", "cam-01", "000", "stereo"),  # - and _ inside a camera name
    ("STEREO_left_07_0003.png", "left_07", "0003", "stereo"),  # the frame is the last part
    ("frame_000/STEREO__000.png", "STEREO__000", "frame_000", None),  # no camera: a plain name
    ("frame_000/TEXTURE_1C-_000.png", "TEXTURE_1C-_000", "frame_000", None),  # camera ends in a letter or digit
]


@pytest.mark.parametrize("name, camera, frame, role", IMAGE_NAMES)
def test_image_names_follow_the_bridge_grammar(name, camera, frame, role):
    assert parse_image_name(name) == ImageName(camera=camera, frame=frame, role=role)


def test_workspace_json_as_the_bridge_writes_it_names_every_view():
    ws = addon_support.sample_workspace()  # written by colmap_bridge.import_rig
    info = read_workspace_info(ws)
    assert info.units == "mm" and info.mm_per_unit == 1.0 and list(info.frames) == ["000"]
    assert info.roles == {"1A": "stereo", "1B": "stereo", "1C": "texture", "2A": "stereo", "2B": "stereo",
                          "2C": "texture"}
    assert sorted(info.pairs) == [("1A", "1B"), ("2A", "2B")]
    views = read_views(ws / "sparse", ws / "images", info).views
    assert sorted((v.frame, v.camera_name, v.role) for v in views) == sorted(
        (frame, camera, info.roles[camera]) for frame, cameras in info.frames.items() for camera in cameras)
    assert all(v.image_path.is_file() for v in views)
    # the names the bridge gave these images parse to the same cameras, frames and roles
    for v in views:
        assert parse_image_name(v.image_name) == ImageName(camera=v.camera_name, frame=v.frame, role=v.role)


def test_workspace_json_faults_name_the_field(tmp_path):
    assert read_workspace_info(tmp_path) is None  # a COLMAP workspace the bridge did not write
    for doc, message in [("{", "not readable as JSON"), ("[]", "JSON object"),
                         ('{"units": "inch"}', "field 'units'"), ('{"frames": {"000": ["a.png"]}}', "field 'frames'"),
                         ('{"roles": {"1A": 3}}', "field 'roles'"), ('{"format": "other"}', "field 'format'")]:
        (tmp_path / "workspace.json").write_text(doc)
        with pytest.raises(ReconstructionError, match=message) as raised:
            read_workspace_info(tmp_path)
        assert str(raised.value).startswith(str(tmp_path / "workspace.json"))


def test_manifest_as_the_bridge_writes_it(tmp_path):
    out = addon_support.sample_output()  # manifest.json from colmap_bridge.pipeline.run.write_manifest
    manifest = read_manifest(out / "manifest.json")
    written = json.loads((out / "manifest.json").read_text())
    assert manifest.units == "mm" and manifest.up == pytest.approx(tuple(written["up"]))
    assert manifest.roles["1C"] == "texture" and ("1A", "1B") in manifest.pairs
    (frame,) = manifest.frames
    assert (frame.name, frame.workspace, frame.mesh) == ("000", out / "frame_000" / "workspace",
                                                         out / "frame_000" / "mesh.ply")
    # where the bake finds the photos of what was imported from it
    photos = photo_source(out, "000")
    assert photos.workspace == frame.workspace and photos.camera_frame is None and photos.roles == manifest.roles
    ws = addon_support.sample_workspace()
    assert photo_source(ws, "000").camera_frame == "000" and photo_source(ws / "sparse").workspace == ws
    two = tmp_path / "out"
    two.mkdir()
    (two / "frame_000").symlink_to(out / "frame_000")
    written["frames"].append({**written["frames"][0], "name": "001"})
    (two / "manifest.json").write_text(json.dumps(written))
    with pytest.raises(ReconstructionError, match="field 'frames': no frame named '007'"):
        photo_source(two, "007")


def test_detect_input_kinds(models, tmp_path):
    ws = addon_support.sample_workspace()
    assert detect(ws)[0] == "workspace"
    assert detect(ws / "sparse")[0] == "model"
    assert detect(ws / "sparse" / "cameras.bin") == ("model", ws / "sparse")
    assert detect(addon_support.sample_output()) == ("output", addon_support.sample_output() / "manifest.json")
    with pytest.raises(ReconstructionError, match="not a reconstruction"):
        detect(tmp_path)
    plan = plan_import(ws / "sparse")  # a bare model finds the images beside it
    assert all(v.image_path.is_file() for v in plan.views) and plan.name == ws.name


def test_progress_parsing():
    assert bridge_process.parse_progress("patch-match:  40%|####      | 4/10 [00:02<00:03]") == pytest.approx(0.4)
    assert bridge_process.parse_progress("stage 3/12: fusion") == pytest.approx(0.25)
    assert bridge_process.parse_progress("read 2.5/3 GB") is None
    assert bridge_process.parse_progress("writing mesh") is None


def test_bridge_command(tmp_path):
    assert bridge_process.bridge_command("no-such-program-here", "", "c", "o") is None
    command = bridge_process.bridge_command(f"{sys.executable} -u", "run {capture} --to {output}", "/a b", "/o")
    assert command == [shutil.which(sys.executable), "-u", "run", "/a b", "--to", "/o"]
    default = bridge_process.bridge_command(sys.executable, "", "cap", "out")
    assert default[1:] == ["reconstruct", "cap", "-o", "out"]


def test_batch_arguments():
    assert bridge_process.batch_arguments("") == "batch {capture} -o {output}"
    assert bridge_process.batch_arguments("", workers=3) == "batch {capture} -o {output} --workers 3"
    assert (bridge_process.batch_arguments("batch {capture} -o {output} -q", " tcp://farm:8786 ", workers=3)
            == "batch {capture} -o {output} -q --scheduler tcp://farm:8786")  # the scheduler's workers
    # batch's frame bar
    assert bridge_process.parse_progress("batch:  50%|#####     | 2/4 [00:10<00:10, done 2, failed 0, running 2]") == 0.5


def test_bridge_process_reports_progress_and_exit(tmp_path):
    script = tmp_path / "fake.py"
    script.write_text("import sys, time\n"
                      "for i in range(1, 5):\n"
                      "    sys.stdout.write(f'\\rwork: {i * 25}%|##|'); sys.stdout.flush(); time.sleep(0.05)\n"
                      "print('\\nfinished'); sys.exit(3)\n")
    process = bridge_process.BridgeProcess([sys.executable, str(script)]).start()
    seen = set()
    while (state := process.poll()).running:
        if state.fraction is not None:
            seen.add(state.fraction)
        time.sleep(0.01)
    assert state.returncode == 3 and state.fraction == 1.0 and state.last_line == "finished"
    assert process.tail(2) == ["work: 100%|##|", "finished"]
    assert not state.cancelled


def test_bridge_process_cancel_terminates(tmp_path):
    script = tmp_path / "slow.py"
    script.write_text("import time\nprint('1/100', flush=True)\ntime.sleep(60)\n")
    process = bridge_process.BridgeProcess([sys.executable, str(script)]).start()
    deadline = time.monotonic() + 20
    while process.poll().fraction is None and time.monotonic() < deadline:
        time.sleep(0.02)
    start = time.monotonic()
    code = process.cancel(grace=5)
    assert time.monotonic() - start < 30 and code != 0  # did not wait for the 60 s sleep
    state = process.poll()
    assert state.cancelled and not state.running and state.fraction == pytest.approx(0.01)
