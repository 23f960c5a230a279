"""Validation and pairing on the layouts a calibrated rig comes in: a parallel pair, a ring with a view
repeated upside down, a dome, a turntable, a rig whose lengths are metres. Pure geometry, no images."""
import numpy as np
import pytest

from colmap_bridge.calibration.camera import CalibratedCamera
from colmap_bridge.rig import Role, StereoPair, detect_pairs, validate_rig
from colmap_bridge.rig.model import Rig
from colmap_bridge.rig.pairs import MAX_BASELINE_RATIO, MIN_BASELINE_RATIO, orientation, pair_geometry
from colmap_bridge.rig.volume import frustum_volume, visibility
from samples.synthetic import face_rig, look_at


def camera(name, centre, target, *, up=(0.0, 1.0, 0.0), f=1000.0, w=1280, h=1024, roll_180=False):
    r, t = look_at(np.asarray(centre, float), np.asarray(target, float), up)
    if roll_180:  # the same view, the camera turned upside down about its optical axis
        r = np.diag([-1.0, -1.0, 1.0]) @ r
        t = np.diag([-1.0, -1.0, 1.0]) @ t
    return CalibratedCamera(name=name, width=w, height=h, fx=f, fy=f, cx=w / 2, cy=h / 2, rotation=r, translation=t)


def stereo_rig(cams, pairs=None):
    return Rig(cameras=cams, roles={c.name: Role.STEREO for c in cams},
               pairs=detect_pairs(cams) if pairs is None else pairs)


def ring(n, radius, *, height=0.0, prefix="ring", f=1000.0):
    out = []
    for i in range(n):
        a = 2 * np.pi * i / n
        out.append(camera(f"{prefix}{i:02d}", [radius * np.sin(a), height, radius * np.cos(a)], [0, 0, 0], f=f))
    return out


def assert_each_camera_in_one_pair_at_most(pairs):
    names = [n for p in pairs for n in (p.reference, p.source)]
    assert len(names) == len(set(names))


def test_parallel_pair_validates_and_pairs_left_to_right():
    # a rectified pair: identical orientation, 120 mm horizontal baseline, optical axes never meet
    left = camera("left", [0, 0, 0], [0, 0, 1000])
    step = 120 * left.rotation[0]  # along the left image's +x: the partner sits to its right
    right = camera("right", step, step + [0, 0, 1000])
    rig = stereo_rig([right, left])
    assert rig.pairs == [StereoPair("left", "right")]  # the left camera is the reference
    assert orientation(left, right) == "horizontal"
    report = validate_rig(rig)
    assert report.ok, report.format_text()
    lo, hi = np.array(report.working_volume["box_mm"][0]), np.array(report.working_volume["box_mm"][1])
    # in front of both cameras, bounded: it ends where disparity falls to a percent of the width
    assert lo[2] > 0 and 1000 < hi[2] < 20000
    assert lo[0] < 60 < hi[0]
    assert report.pairs[0]["orientation"] == "horizontal" and report.pairs[0]["convergence_deg"] == pytest.approx(0, abs=1e-6)
    assert all(c["sees_volume"] > 0.5 for c in report.cameras)


def test_ring_with_views_repeated_upside_down():
    # sixteen views on a ring, two of them taken again from the same place with the camera rolled 180 degrees
    cams = ring(16, 500.0)
    dupes = [camera(f"{c.name}_rolled", c.center, [0, 0, 0], roll_180=True) for c in cams[:2]]
    rig = stereo_rig(cams + dupes)
    assert_each_camera_in_one_pair_at_most(rig.pairs)
    by_name = {c.name: c for c in rig.cameras}
    for p in rig.pairs:  # never a camera with its own repeat; always near neighbours on the ring
        g = pair_geometry(by_name[p.reference], by_name[p.source], frustum_volume(rig.cameras))
        assert g["baseline_mm"] > 100 and MIN_BASELINE_RATIO <= g["baseline_depth_ratio"] <= MAX_BASELINE_RATIO
        assert g["convergence_deg"] < 45
    assert len(rig.pairs) >= 8
    report = validate_rig(rig)
    assert report.ok, report.format_text()
    repeated = [f for f in report.findings if f.level == "warning" and "one place" in f.message]
    assert {f.subject for f in repeated} == {"ring00/ring00_rolled", "ring01/ring01_rolled"}
    # named explicitly as a pair (a hand-written rig.toml), a repeat is an error: no depth between them
    forced = validate_rig(stereo_rig(cams + dupes, [StereoPair("ring00", "ring00_rolled")]))
    assert not forced.ok
    assert any(f.subject == "ring00/ring00_rolled" and f.level == "error" and "baseline" in f.message
               for f in forced.findings)


def test_long_camera_names_never_run_into_their_columns():
    cams = [c.replace(name=f"templeSR{i + 1:04d}") for i, c in enumerate(ring(4, 500.0))]
    text = validate_rig(stereo_rig(cams)).format_text()
    rows = [line for line in text.splitlines() if line.startswith("templeSR")]
    assert rows and all(line.split()[1] in ("stereo", "texture") or "/" in line.split()[0] for line in rows)


def test_dome_validates_and_pairs_neighbours():
    # three rings at 10, 35 and 60 degrees of elevation, all aimed at the centre
    cams = []
    for k, (elev, n) in enumerate(((10, 12), (35, 10), (60, 6))):
        e = np.radians(elev)
        for i in range(n):
            a = 2 * np.pi * (i + 0.5 * k) / n
            centre = 700.0 * np.array([np.cos(e) * np.sin(a), -np.sin(e), np.cos(e) * np.cos(a)])  # y down: above
            cams.append(camera(f"d{k}{i:02d}", centre, [0, 0, 0], up=(0.0, -1.0, 0.0) if elev > 80 else (0, 1, 0)))
    rig = stereo_rig(cams)
    report = validate_rig(rig)
    assert report.ok, report.format_text()
    assert np.linalg.norm(report.working_volume["centre_mm"]) < 50  # the point all of them look at
    assert len(rig.pairs) >= 10
    assert_each_camera_in_one_pair_at_most(rig.pairs)
    assert all(p["convergence_deg"] < 45 and p["overlap"] >= 0.5 for p in report.pairs)


def test_turntable_views_pair_with_their_neighbours():
    # one camera, the object turned by 10 degrees per shot: 36 views on a circle, looking slightly down
    cams = []
    for i in range(36):
        a = np.radians(10 * i)
        cams.append(camera(f"turn{i:03d}", [400 * np.sin(a), -150, 400 * np.cos(a)], [0, 0, 0], f=1400.0))
    rig = stereo_rig(cams)
    assert len(rig.pairs) == 18 and validate_rig(rig).ok
    index = {c.name: i for i, c in enumerate(cams)}
    for p in rig.pairs:  # 10 degrees apart (the shortest baseline), never across the table
        assert min((index[p.reference] - index[p.source]) % 36, (index[p.source] - index[p.reference]) % 36) == 1


def test_lengths_in_metres_are_flagged():
    metres = [c.replace(translation=c.translation / 1000.0) for c in face_rig()]  # the face rig's lengths in m
    rig = Rig(cameras=metres, roles={c.name: Role.STEREO if c.name[1] != "C" else Role.TEXTURE for c in metres},
              pairs=[StereoPair("1A", "1B"), StereoPair("2A", "2B")])
    report = validate_rig(rig)
    units = [f for f in report.findings if "metres" in f.message]
    assert units and any(f.subject == "rig" for f in units) and any(f.subject == "1A/1B" for f in units)
    # the geometry itself scales: the same rig in mm raises no such warning
    mm = validate_rig(Rig(cameras=face_rig(), roles=rig.roles, pairs=rig.pairs))
    assert not [f for f in mm.findings if "metres" in f.message]


def test_camera_seeing_nothing_is_named():
    cams = ring(8, 500.0)
    away = cams[3]
    cams[3] = camera(away.name, away.center, 2 * away.center)  # turned round, facing outwards
    report = validate_rig(stereo_rig(cams))
    assert not report.ok
    assert any(f.subject == away.name and f.level == "error" and "does not see the working volume" in f.message for f in report.findings)
    assert all(away.name not in (p.reference, p.source) for p in detect_pairs(cams))


def test_volume_is_what_the_cameras_see_together():
    cams = ring(12, 500.0)
    volume = frustum_volume(cams)
    seen = visibility(cams, volume.samples).sum(axis=0)
    assert seen.min() >= volume.min_views >= 2
    assert np.all(np.abs(volume.centre) < 30) and volume.radius_mm < 500  # inside the ring, around its centre


def test_rig_toml_names_pairs_of_any_orientation(tmp_path):
    from colmap_bridge.errors import RigError
    from colmap_bridge.rig import read_rig, write_rig

    cams = ring(12, 500.0)
    path = write_rig(tmp_path / "rig.toml", stereo_rig(cams, []))
    assert read_rig(path).pairs == []  # written without pairs: none, not the ones geometry would find
    text = path.read_text().replace("pairs = []\n", "")
    path.write_text(text)
    assert len(read_rig(path).pairs) == 6  # no pairs key: from geometry
    # explicit pairs, across the ring's order; the older keys (top/bottom) still read
    path.write_text(text + '\n[[pairs]]\nreference = "ring00"\nsource = "ring02"\n\n[[pairs]]\ntop = "ring03"\nbottom = "ring05"\n')
    assert read_rig(path).pairs == [StereoPair("ring00", "ring02"), StereoPair("ring03", "ring05")]
    path.write_text(text + '\n[[pairs]]\nreference = "ring01"\nsource = "ring01"\n')
    with pytest.raises(RigError, match=r"pairs\[0\].*itself"):
        read_rig(path)
    path.write_text(text + '\n[[pairs]]\nreference = "ring01"\nsource = "ring99"\n')
    with pytest.raises(RigError, match=r"pairs\[0\].*ring99"):
        read_rig(path)
