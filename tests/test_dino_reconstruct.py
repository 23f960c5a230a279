"""``reconstruct`` with defaults on a real textureless object: the tests' copy of Middlebury's
dinoSparseRing (8 ring views of a matte white plaster dinosaur, 320x240), matched at half that size.
SIFT finds almost nothing on it, so the depth ranges come from the working volume; the cloud must be
the object (inside the box its README gives) and cover it in every view."""
import json

import numpy as np
import pytest

from colmap_bridge import ReconstructOptions, reconstruct
from colmap_bridge.evaluate.capture_truth import box_share, foreground, foreground_coverage
from colmap_bridge.fusion.cloud import read_fused
from colmap_bridge.rig import load_capture

from .conftest import DINO

BOX_M = ((-0.061897, -0.018874, -0.057845), (0.010897, 0.068227, 0.015495))  # the set's README, metres
FOREGROUND = 0.19  # the README's silhouette threshold (colour values 0..1)


@pytest.fixture(scope="module")
def dino(tmp_path_factory):
    out = tmp_path_factory.mktemp("dino") / "out"
    return out, reconstruct(DINO, out, ReconstructOptions(max_image_size=160))


def test_dino_reconstructs_with_defaults(dino):
    out, result = dino
    (frame,) = result.frames
    meta = json.loads((frame.workspace / "workspace.json").read_text())
    assert meta["sparse"]["num_points3D"] < 40 * len(meta["depth_ranges"])  # few sparse points: a textureless subject
    cloud = read_fused(frame.fused)
    lo, hi = 1000 * np.array(BOX_M[0]), 1000 * np.array(BOX_M[1])
    assert len(cloud.xyz) > 3000
    assert box_share(cloud.xyz, lo, hi, margin_mm=5.0) >= 0.97
    capture = load_capture(DINO)
    cover = {}
    for cam, path in capture.frames[0].images.items():
        cover[cam] = foreground_coverage(capture.rig.camera(cam), foreground(path, FOREGROUND), cloud.xyz, cloud.normals)
    # the far side of a ring's object is another view's near side: every view's object is mostly covered
    assert min(cover.values()) > 0.45 and np.mean(list(cover.values())) > 0.55, cover
    assert "patchmatch" in frame.matchers  # auto: PatchMatch everywhere
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["matchers"]) == set(frame.matchers)
    assert (out / "frame_000").is_dir()  # images in the capture folder itself: one frame, key 000

