"""Silhouettes: conservative masks from a dark backdrop, COLMAP mask folders, none."""
import cv2
import numpy as np
import pytest

from colmap_bridge.errors import BridgeError
from colmap_bridge.volume.silhouettes import (SilhouetteOptions, backdrop_threshold, mask_path, overlay, silhouettes,
                                              threshold_silhouette, touches_border)


def _subject(noise=1.5, seed=0):
    """A bright textured disc with dark limbs and a dark shadowed patch on a near-black noisy backdrop."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:240, 0:320]
    r = np.hypot(x - 150, y - 120) / 80.0
    inside = r < 1
    shade = np.sqrt(np.clip(1 - r**2, 0, 1))  # Lambert on a sphere lit from the camera: dark at the limb
    tex = 0.6 + 0.4 * rng.random((240, 320))
    img = np.where(inside, 200 * shade * tex, 3.0)
    img[100:112, 140:160] = 4.0  # a shadow inside the subject, as dark as the backdrop
    img = np.clip(img + rng.normal(0, noise, img.shape), 0, 255).astype(np.uint8)
    return img, inside


def test_threshold_silhouette_is_conservative():
    img, truth = _subject()
    sil = threshold_silhouette(img)
    assert sil[truth].all()  # dark limbs and the shadowed patch stay foreground
    assert sil.sum() < 1.15 * truth.sum()  # and the backdrop stays background
    assert not touches_border(sil)
    # Middlebury's recipe
    recipe = threshold_silhouette(img, SilhouetteOptions(threshold=0.19, dilate_px=10, erode_px=7))
    assert recipe.sum() <= sil.sum()


def test_threshold_lies_just_above_the_backdrop():
    img, truth = _subject(noise=1.0)
    thr = backdrop_threshold(img / 255.0)
    assert 0.01 < thr < 0.1
    colour = np.dstack([img // 3, img, img // 2])  # bright in one channel is enough
    assert threshold_silhouette(colour)[truth].all()


def test_subject_cut_by_the_border_is_not_eroded_at_the_border():
    img, _ = _subject()
    cut = img[:, 150:]  # the disc runs off the left edge
    sil = threshold_silhouette(cut)
    assert touches_border(sil)
    assert sil[60:180, 0].all()


def test_mask_folder_in_colmaps_convention(tmp_path):
    img, truth = _subject()
    (tmp_path / "sub").mkdir()
    cv2.imwrite(str(mask_path(tmp_path, "sub/a.png")), np.where(truth, 255, 0).astype(np.uint8))
    assert mask_path(tmp_path, "sub/a.png") == tmp_path / "sub" / "a.png.png"
    out = silhouettes({"sub/a.png": img, "b.png": img}, SilhouetteOptions(source="masks", mask_dir=str(tmp_path)))
    assert np.array_equal(out["sub/a.png"], truth)
    assert out["b.png"] is None  # no mask: this image carves nothing
    cv2.imwrite(str(tmp_path / "c.png.png"), np.zeros((10, 10), np.uint8))
    with pytest.raises(BridgeError, match="c.png.png.*10x10"):
        silhouettes({"c.png": img}, SilhouetteOptions(source="masks", mask_dir=str(tmp_path)))
    assert silhouettes({"a": img}, SilhouetteOptions(source="none")) == {"a": None}


def test_options_refuse_shrinking_silhouettes():
    with pytest.raises(BridgeError, match="erode_px"):
        SilhouetteOptions(dilate_px=3, erode_px=5).validate()
    with pytest.raises(BridgeError, match="source"):
        SilhouetteOptions(source="magic").validate()
    with pytest.raises(BridgeError, match="mask_dir"):
        SilhouetteOptions(source="masks").validate()


def test_overlay_shows_the_silhouette():
    img, truth = _subject()
    pic = overlay(img, threshold_silhouette(img))
    assert pic.shape == img.shape + (3,) and pic.dtype == np.uint8
    assert not np.array_equal(pic[5, 5], np.repeat(img[5, 5], 3))  # background tinted
    assert np.array_equal(overlay(img, None), cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
