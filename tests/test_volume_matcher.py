"""Space carving as the optional ``carve`` matcher: its maps against the true surface, and fusion
keeping a carved pixel only where stereo left that pixel empty."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from colmap_bridge import import_rig
from colmap_bridge.errors import OptionsError
from colmap_bridge.fusion.sources import CombineOptions, SourceMaps, combine
from colmap_bridge.mvs.registry import MATCHERS, parse_matchers
from colmap_bridge.volume import threshold_silhouette
from colmap_bridge.volume.matcher import KIND, CarveMatcherOptions, run_carve
from colmap_bridge.workspace import DenseWorkspace


def _maps(depth, confidence=None):
    return SourceMaps(depth.astype(np.float32), np.zeros(depth.shape + (3,), np.float32), confidence)


def test_fusion_keeps_a_carved_pixel_only_where_stereo_has_none():
    h, w = 20, 30
    pm = np.zeros((h, w))
    pm[:, :15] = 500.0
    sg = np.zeros((h, w))
    sg[:10, 15:] = 501.0
    carve = np.full((h, w), 503.0)
    maps = {"patchmatch": _maps(pm), "seedgrow": _maps(sg, np.full((h, w), 0.9, np.float32)),
            "carve": _maps(carve, np.full((h, w), 0.3, np.float32))}
    out, stats = combine(maps, CombineOptions())
    left = out["carve"].depth > 0
    assert not left[:, :15].any() and not left[:10, 15:].any() and left[10:, 15:].all()
    assert stats["carve_left_to_stereo"] == h * w - left.sum()
    # the carved pixels, far from PatchMatch's (3 mm), veto nothing: only sure stereo vetoes stereo
    assert (out["patchmatch"].depth > 0).sum() == (pm > 0).sum()
    # and alone (no stereo matcher) carving keeps everything
    alone, _ = combine({"carve": _maps(carve, np.full((h, w), 0.3, np.float32))}, CombineOptions())
    assert (alone["carve"].depth > 0).all()


def test_carving_is_optional_and_its_options_are_checked():
    assert "carve" not in parse_matchers(None) and parse_matchers("patchmatch,carve") == ("patchmatch", "carve")
    assert MATCHERS["carve"].writes_confidence and MATCHERS["carve"].map_kind == KIND
    with pytest.raises(OptionsError, match="min_views"):
        CarveMatcherOptions(min_views=1).validate()
    with pytest.raises(OptionsError, match="confidence"):
        CarveMatcherOptions(confidence=0.0).validate()


DINO = Path(__file__).parent / "data" / "dinoSparseRing"
BOX = (np.array([-61.897, -18.874, -57.845]), np.array([10.897, 68.227, 15.495]))  # mm, from the set's notes


def test_carve_maps_of_the_dino_ring_fill_its_silhouettes_inside_its_box(tmp_path):
    """Real photographs (8 views around the matte, untextured dinosaur): carving is the matcher that
    answers there. Every carved pixel back-projects into the set's bounding box, and the maps fill
    each view's silhouette; the carving itself is checked against analytic shapes in
    test_volume_carve.py."""
    size = 160
    import_rig(DINO, tmp_path / "ws")
    ws = DenseWorkspace(tmp_path / "ws")
    stats = run_carve(ws.path, CarveMatcherOptions(max_image_size=size))
    assert stats["pixels"] > 0 and sum(stats["removed_per_pass"]) > 0  # it carved, from the hull inward
    cover = []
    for name in ws.stereo_images:
        view = ws.matching_view(name, size)
        depth = ws.read_map(name, KIND)
        conf = ws.read_map(name, KIND, "confidence")
        normal = ws.read_map(name, KIND, "normal")
        assert depth.shape == (view.height, view.width)
        got = depth > 0
        assert np.all(conf[got] == np.float32(0.3)) and np.all(conf[~got] == 0)
        # COLMAP's depth maps: the ray through pixel (col, row) is K^-1 (col, row, 1)
        rows, cols = np.nonzero(got)
        cam_pts = (np.stack([cols, rows, np.ones_like(cols)], 1) @ np.linalg.inv(view.K).T) * depth[got][:, None]
        world = (cam_pts - view.t) @ view.R
        assert np.all((world > BOX[0] - 5) & (world < BOX[1] + 5), axis=1).mean() > 0.99
        img = cv2.resize(cv2.imread(str(DINO / name)), (view.width, view.height), interpolation=cv2.INTER_AREA)
        sil = threshold_silhouette(img)
        cover.append((got & sil).sum() / sil.sum())
        assert (got & ~sil).sum() <= 0.05 * got.sum(), name  # and not much beyond it
        assert np.all(normal[got][:, 2] < 0)  # normals face the camera
    # the silhouettes are mostly filled: measured min 0.82, mean 0.88 at 160 px when written (carving
    # dents the thin legs and tail at 1.2 mm voxels; the hull alone covers 0.97); a regression guard
    assert min(cover) > 0.75 and np.mean(cover) > 0.85, cover
