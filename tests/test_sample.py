"""The committed sample capture: its calibration, its renders and its ground truth agree."""
import filecmp
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from colmap_bridge.calibration import read_calibration
from colmap_bridge.exr import read_exr
from colmap_bridge.meshio import read_mesh, read_ply
from colmap_bridge.rig import load_capture, validate_rig
from samples.generator.ground_truth import ensure_ground_truth, settings_of
from samples.generator.markers import detect_markers, match

SAMPLE = Path(__file__).resolve().parents[1] / "samples" / "face_rig"
CAMERAS = ["1A", "1B", "1C", "2A", "2B", "2C"]
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
ISOLATED_PX = 12.0  # markers closer than this to another in an image may merge into one blob


@pytest.fixture(scope="session")
def ground_truth(tmp_path_factory):
    return ensure_ground_truth(SAMPLE, cache=tmp_path_factory.mktemp("gt"))


@pytest.mark.parametrize("source", ["calib/calib_{}.tka", "tsai/calib_{}.cal"])
@pytest.mark.parametrize("name", CAMERAS)
def test_calibration_read_back_reprojects_the_rendered_markers(name, source):
    image = cv2.imread(str(SAMPLE / "markers" / f"MARKERS_{name}.png"), cv2.IMREAD_UNCHANGED)
    cam = read_calibration(SAMPLE / source.format(name))[0]
    cam = cam.replace(height=cam.height or image.shape[0])  # Tsai files do not store the height
    points = np.loadtxt(SAMPLE / "markers" / "markers.txt")
    uv, z = cam.project(points)
    gaps = np.linalg.norm(uv[:, None] - uv[None], axis=2) + np.eye(len(uv)) * 1e9
    isolated = (gaps.min(axis=1) > ISOLATED_PX) & cam.in_image(uv, margin=5)
    assert isolated.sum() >= 10
    found = detect_markers(image)
    err = match(found, uv[isolated])
    assert not np.any(np.isnan(err)), "a marker was not found where the calibration puts it"
    assert err.max() <= 0.05


@pytest.mark.parametrize("name", CAMERAS)
def test_renders_and_ground_truth_depth_share_the_silhouette(name, ground_truth):
    prefix = "TEXTURE" if name.endswith("C") else "STEREO"
    img = cv2.imread(str(SAMPLE / "frame_000" / f"{prefix}_{name}_000.png"), cv2.IMREAD_GRAYSCALE)
    depth = read_exr(ground_truth / "ground_truth" / "frame_000" / f"depth_{name}.exr")
    fg, gt = img > 5, depth > 0
    assert (fg & gt).sum() / (fg | gt).sum() >= 0.98


def test_regeneration_is_byte_identical(ground_truth, tmp_path):
    again = ensure_ground_truth(SAMPLE, cache=tmp_path)
    files = sorted(p.relative_to(ground_truth) for p in ground_truth.rglob("*") if p.is_file())
    assert len(files) > 20
    for rel in files:
        assert filecmp.cmp(ground_truth / rel, again / rel, shallow=False), rel
    # and the committed calibration is what the generator writes for these settings
    for rel in [p.relative_to(ground_truth) for p in (ground_truth / "calib").iterdir()] + \
               [p.relative_to(ground_truth) for p in (ground_truth / "tsai").iterdir()] + [Path("markers/markers.txt")]:
        assert_same_text_and_numbers(ground_truth / rel, SAMPLE / rel)


def assert_same_text_and_numbers(a: Path, b: Path) -> None:
    """The same file up to the last bits of its numbers: BLAS kernels chosen per CPU round the
    rotation products differently, so a regenerated calibration may differ from the committed one
    in its 17th digit (1e-16 mm), which is no change of the rig."""
    ta, tb = a.read_text(), b.read_text()
    assert NUMBER.sub("#", ta) == NUMBER.sub("#", tb), a.name
    na = np.array([float(x) for x in NUMBER.findall(ta)])
    nb = np.array([float(x) for x in NUMBER.findall(tb)])
    np.testing.assert_allclose(na, nb, rtol=1e-12, atol=1e-9, err_msg=a.name)


def test_ground_truth_contents(ground_truth):
    gt = ground_truth / "ground_truth" / "frame_000"
    ply = read_ply(gt / "mesh.ply")
    views = ply["face"]["stereo_views"]
    assert views.max() == 4 and (views >= 2).mean() > 0.3  # the front is seen by both pairs
    assert ((views == 1).sum() > 0)  # and some surface by one camera only
    v, f = read_mesh(gt / "mesh.ply")
    extent = v.max(axis=0) - v.min(axis=0)
    assert 140 < extent[0] < 170 and 200 < extent[1] < 220  # life-size head, mm
    depth = read_exr(gt / "depth_1A.exr")
    assert depth.shape == (1024, 1280) and 650 < depth[depth > 0].min() < depth.max() < 950
    mask = cv2.imread(str(gt / "mask_1A.png"), cv2.IMREAD_GRAYSCALE)
    assert set(np.unique(mask)) <= {0, 255} and ((mask > 0) & (depth == 0)).sum() == 0


def test_sample_is_a_valid_capture():
    capture = load_capture(SAMPLE)
    assert capture.rig.names == CAMERAS
    assert [(p.reference, p.source) for p in capture.rig.pairs] == [("1A", "1B"), ("2A", "2B")]
    assert [c.name for c in capture.rig.texture_cameras] == ["1C", "2C"]
    report = validate_rig(capture.rig)
    assert report.ok
    assert all(c["corner_distortion_px"] > 3 for c in report.cameras)  # several pixels at the corners
    assert settings_of(SAMPLE).width == 1280


def test_sample_sparse_points_lie_on_the_true_surface(ground_truth, tmp_path):
    import pycolmap

    from colmap_bridge import import_rig
    from colmap_bridge.evaluate import MeshDistance

    import_rig(SAMPLE, tmp_path / "ws")
    rec = pycolmap.Reconstruction(str(tmp_path / "ws" / "sparse"))
    xyz = np.array([p.xyz for p in rec.points3D.values()])
    assert len(xyz) > 2000
    d = MeshDistance(*read_mesh(ground_truth / "ground_truth" / "frame_000" / "mesh.ply")).query(xyz)
    assert np.median(d) < 0.1 and np.percentile(d, 90) < 0.5
