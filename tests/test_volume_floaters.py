"""Floaters the hull removes: the small synthetic rig with speckled spheres beside the subject
(samples.synthetic's ``clutter``), which stereo matches as well as the subject, and the subject's
own masks. The hull from the masks leaves the spheres out, so the fused-point filter drops every
point on them and none on the subject. The depth bounds are off here: with them PatchMatch never
matches the spheres' pixels (their rays miss the hull), and there would be nothing to filter
(bench_volume's floaters rows measure both). Matching at 256 px to stay fast."""
from dataclasses import replace

import numpy as np
import pytest

from colmap_bridge import ReconstructOptions, reconstruct
from colmap_bridge.evaluate.distance import MeshDistance
from colmap_bridge.fusion.cloud import read_fused
from colmap_bridge.volume.stage import load_workspace_hull, read_record
from colmap_bridge.workspace import DenseWorkspace
from samples.synthetic import Ellipsoid, clutter_spheres, face_rig, synthesize_capture

from .fixtures.meshes import ellipsoid_mesh

SIZE = 256
CLUTTER = 4


@pytest.fixture(scope="module")
def cluttered(tmp_path_factory):
    cap = synthesize_capture(tmp_path_factory.mktemp("clutter") / "cap", width=640, height=512, clutter=CLUTTER)
    out = tmp_path_factory.mktemp("clutter_out") / "out"
    base = ReconstructOptions(max_image_size=SIZE, matchers=("patchmatch",), gt=None)
    hull = replace(base.hull, silhouettes="masks", mask_dir=str(cap / "masks"), bound_depths=False)
    options = replace(base, hull=hull)
    reconstruct(cap, out, options)
    return cap, out / "frame_000"


def _spheres():
    cams = face_rig(width=640, height=512, fx=2600.0 * 640 / 1280)
    return clutter_spheres(cams, Ellipsoid(), CLUTTER)


def _off_spheres(xyz):
    """Distance (mm) of each point from the nearest clutter sphere's surface."""
    return np.min([np.abs(np.linalg.norm(xyz - np.asarray(s.centre), axis=1) - s.axes[0]) for s in _spheres()], axis=0)


def test_stereo_matches_the_clutter_and_the_hull_filter_drops_it(cluttered):
    cap, folder = cluttered
    ws = DenseWorkspace(folder / "workspace")
    assert read_record(ws)["source"] == "masks"
    hull = load_workspace_hull(ws)
    raw = read_fused(folder / "workspace" / "fused.ply")
    fused = read_fused(folder / "fused.ply")
    on_clutter = _off_spheres(raw.xyz) < 1.0
    # real floaters: fused points on the spheres (real surface, matched like the subject; measured
    # 58 points on 3 of the 4 when written: at 256 px a sphere is 7 pixels across)
    assert on_clutter.sum() > 30, on_clutter.sum()
    centres = np.array([s.centre for s in _spheres()])
    owner = np.argmin(np.linalg.norm(raw.xyz[on_clutter, None] - centres[None], axis=2), axis=1)
    assert len(np.unique(owner)) >= CLUTTER - 2
    # the spheres lie outside the hull from the subject's masks, by more than its tolerance
    assert not hull.contains(centres, hull.tolerance_mm).any()
    # ... and the filter takes every point on them, and none near the subject
    assert not (_off_spheres(fused.xyz) < 2.0).any()
    truth = MeshDistance(*ellipsoid_mesh(Ellipsoid(), 120, 240))
    d_raw = truth.query(raw.xyz)
    kept = hull.contains(raw.xyz, hull.tolerance_mm)
    assert np.all(kept[d_raw <= hull.tolerance_mm])
