"""Rig geometry, the report, and the editable rig.toml."""
import shutil

import numpy as np
import pytest

from colmap_bridge.errors import RigError
from colmap_bridge.rig import Role, StereoPair, detect_pairs, load_capture, read_rig, validate_rig, write_rig
from colmap_bridge.rig.model import Rig
from samples.synthetic import face_rig, look_at


def test_vertical_pairs_come_from_geometry_not_names():
    cams = [c.replace(name=f"cam{i}") for i, c in enumerate(face_rig())]  # 1A 1B 1C 2A 2B 2C -> cam0..cam5
    stereo = [cams[i] for i in (4, 0, 3, 1)]  # shuffled: 2B 1A 2A 1B
    assert set(detect_pairs(stereo)) == {StereoPair("cam0", "cam1"), StereoPair("cam3", "cam4")}


def test_cameras_side_by_side_pair_in_their_own_orientation():
    from colmap_bridge.rig.pairs import orientation

    cams = face_rig()
    a, c = cams[0], cams[2]  # 1A and 1C differ mostly sideways: a pair too, not a vertical one
    (pair,) = detect_pairs([a, c])
    assert {pair.reference, pair.source} == {"1A", "1C"} and orientation(a, c) != "vertical"


def test_report_numbers(small_capture):
    capture = load_capture(small_capture)
    report = validate_rig(capture.rig)
    assert report.ok
    assert [(p["reference"], p["source"]) for p in report.pairs] == [("1A", "1B"), ("2A", "2B")]
    for p in report.pairs:
        assert p["baseline_mm"] == pytest.approx(200.0, abs=0.5)
        assert 10 < p["convergence_deg"] < 20
        assert p["overlap"] > 0.9
    wv = report.working_volume  # the subject sits at the origin, inside the volume the cameras share
    assert np.all(np.array(wv["box_mm"][0]) < -50) and np.all(np.array(wv["box_mm"][1]) > 50)
    assert wv["radius_mm"] < 800  # bounded: the cameras converge
    assert {c["name"]: c["role"] for c in report.cameras}["1C"] == "texture"
    assert all(c["colmap_max_residual_px"] <= 0.01 for c in report.cameras)
    assert "1A/1B" in report.format_text()


def test_camera_looking_away_is_an_error(small_capture):
    rig = load_capture(small_capture).rig
    bad = rig.cameras[1]
    r, t = look_at(bad.center, bad.center + (bad.center - np.zeros(3)))  # faces away from the subject
    cameras = [c if c.name != bad.name else bad.replace(rotation=r, translation=t) for c in rig.cameras]
    report = validate_rig(Rig(cameras=cameras, roles=rig.roles, pairs=rig.pairs))
    assert not report.ok
    assert any(f.subject == bad.name and f.level == "error" for f in report.findings)


def test_rig_toml_round_trip_and_hand_edits(small_capture, tmp_path):
    capture = load_capture(small_capture)
    path = write_rig(tmp_path / "rig.toml", capture.rig)
    rig = read_rig(path)
    assert rig.names == capture.rig.names and rig.pairs == capture.rig.pairs
    for a, b in zip(rig.cameras, capture.rig.cameras):
        pts = np.random.default_rng(1).normal(0, 60, (50, 3))
        np.testing.assert_allclose(a.project(pts)[0], b.project(pts)[0], atol=1e-9)

    # a rig.toml inside a capture replaces its calibration files; roles and pairs are the user's
    edited = tmp_path / "capture"
    shutil.copytree(small_capture, edited)
    shutil.rmtree(edited / "calib")
    text = path.read_text().replace('name = "1C"\nrole = "texture"', 'name = "1C"\nrole = "stereo"')
    (edited / "rig.toml").write_text(text)
    assert load_capture(edited).rig.roles["1C"] is Role.STEREO

    (edited / "rig.toml").write_text(text.replace('role = "stereo"', 'role = "projector"', 1))
    with pytest.raises(RigError, match=r"cameras\[1A\]\.role.*unknown role 'projector'"):
        load_capture(edited)


def test_pairs_absent_from_rig_toml_are_detected(small_capture, tmp_path):
    text = write_rig(tmp_path / "rig.toml", load_capture(small_capture).rig).read_text()
    (tmp_path / "rig.toml").write_text(text[: text.index("[[pairs]]")])
    assert [(p.reference, p.source) for p in read_rig(tmp_path / "rig.toml").pairs] == [("1A", "1B"), ("2A", "2B")]
