"""The visual hull and carving on real photographs: a reduced Middlebury dinoSparseRing."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from colmap_bridge.calibration import ReaderOptions, read_calibration
from colmap_bridge.calibration.options import LengthUnit
from colmap_bridge.volume import (CarveOptions, HullOptions, PinholeCamera, SilhouetteOptions, space_carve,
                                  threshold_silhouette, visual_hull)
from colmap_bridge.volume.raster import rasterize

DATA = Path(__file__).parent / "data" / "dinoSparseRing"
BOX = (np.array([-61.897, -18.874, -57.845]), np.array([10.897, 68.227, 15.495]))  # mm, from the set's notes


@pytest.fixture(scope="module")
def dino():
    cams = read_calibration(DATA / "dinoSR_par.txt", ReaderOptions(krt_unit=LengthUnit.M))
    pins, imgs = [], []
    for c in cams:
        img = cv2.imread(str(DATA / c.image_name))
        imgs.append(img)
        pins.append(PinholeCamera(K=c.K, R=c.rotation, t=c.translation, width=img.shape[1], height=img.shape[0],
                                  name=c.image_name))
    # the set's recipe at half size
    sils = [threshold_silhouette(im, SilhouetteOptions(threshold=0.19, dilate_px=5, erode_px=4)) for im in imgs]
    lo, hi = BOX[0] - 60, BOX[1] + 60  # loose: the hull has to find the object
    hull = visual_hull(pins, sils, lo, hi, HullOptions(voxel_mm=1.0))
    return pins, imgs, sils, hull


def test_dino_hull_is_the_object_and_covers_every_silhouette(dino):
    pins, _, sils, hull = dino
    assert any(hull.border_cut)  # some views cut the dinosaur at the border
    verts, faces = hull.mesh()
    inside = np.all((verts >= BOX[0] - 5) & (verts <= BOX[1] + 5), axis=1)
    assert inside.mean() > 0.97
    for pin, sil in zip(pins, sils):
        _, _, ids = rasterize(pin, verts, faces)
        # nearly all of every silhouette: what is missing is where the other views disagree with it
        assert np.mean(ids[sil] >= 0) > 0.97


def test_dino_carving_stays_in_the_box_and_keeps_the_silhouettes(dino):
    pins, imgs, sils, hull = dino
    res = space_carve(pins, [cv2.cvtColor(im, cv2.COLOR_BGR2RGB) for im in imgs], hull, CarveOptions(voxel_mm=1.0),
                      silhouettes=sils)
    verts, faces = res.mesh()
    inside = np.all((verts >= BOX[0] - 5) & (verts <= BOX[1] + 5), axis=1)
    assert inside.mean() > 0.97
    occ0, _ = hull.occupancy(res.voxel_mm)
    assert 0 < res.occupancy.sum() < occ0.sum()  # it carved something, not everything
    cover = [np.mean(rasterize(p, verts, faces)[2][s] >= 0) for p, s in zip(pins, sils)]
    assert min(cover) > 0.9
