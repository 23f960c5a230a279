"""The fusion tests' stand-in second matcher (samples/standin.py) is what it claims to be."""
import shutil

import numpy as np

from colmap_bridge.mvs.patchmatch import PatchMatchOptions, patch_match
from colmap_bridge.workspace import DenseWorkspace
from samples.standin import StandIn, ellipsoid_truth, write_standin_maps
from samples.synthetic import Ellipsoid


def test_standin_maps_follow_the_truth(small_workspace, tmp_path):
    ws = shutil.copytree(small_workspace.workspace, tmp_path / "ws")
    dws = DenseWorkspace(ws)
    # the stand-in takes its size from PatchMatch's maps; one cheap photometric pass gives them
    patch_match(ws, PatchMatchOptions(max_image_size=160, num_iterations=1, geom_consistency=False, coarse_iterations=0))
    for name in dws.sources:
        dws.write_map(name, "geometric", dws.read_map(name, "photometric"))
        dws.write_map(name, "geometric", dws.read_map(name, "photometric", "normal"), "normal")
    truth = ellipsoid_truth(Ellipsoid())
    shares = write_standin_maps(ws, truth, StandIn(outlier_share=0.0))
    views = {v.name: v for v in dws.views()}
    for name, share in shares.items():
        d = dws.read_map(name, "seedgrow")
        n = dws.read_map(name, "seedgrow", "normal")
        gt, gn = truth(views[name].scaled(d.shape[1], d.shape[0]))
        valid = d > 0
        assert 0.05 < share and valid.sum() > 1000
        assert abs(np.std(d[valid] - gt[valid]) - 0.06) < 0.01  # the noise asked for, nothing else
        assert np.all(np.einsum("ij,ij->i", n[valid], gn[valid]) > 0.999)
        # normals face the camera: the ray to the pixel runs against them
        rows, cols = np.nonzero(valid)
        rays = np.stack([cols, rows, np.ones_like(cols)], 1) @ np.linalg.inv(views[name].scaled(d.shape[1], d.shape[0]).K).T
        assert np.all(np.einsum("ij,ij->i", rays, n[valid]) < 0)
