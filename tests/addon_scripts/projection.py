"""Import the sample workspace and a model of awkward cameras (binary and 3.x text); print the largest
|Blender projection - pycolmap projection| in pixels per camera as one JSON line.

    python tests/addon_scripts/projection.py MODELS_DIR
"""
import json
import sys
import time
from pathlib import Path

import bpy
import numpy as np
import pycolmap

from blender_addon.blender import blend_files
from blender_addon.blender.scene import import_reconstruction
from tests.fixtures import addon_support

bpy.ops.wm.read_factory_settings(use_empty=True)
workspace = addon_support.sample_workspace()
models = addon_support.synthetic_model(Path(sys.argv[1]))
report, seconds = {}, {}
sample_points = np.array([p.xyz for p in pycolmap.Reconstruction(str(workspace / "sparse")).points3D.values()])
random_points = np.random.default_rng(1).uniform(-200, 200, (500, 3))
for label, source, model, points in [("sample", workspace, workspace / "sparse", sample_points),
                                     ("awkward_bin", models["bin"], models["bin"], random_points),
                                     ("awkward_txt", models["txt"], models["txt"], random_points)]:
    blend_files.clear_scene()
    start = time.perf_counter()
    result = import_reconstruction(bpy.context, source)
    seconds[label] = time.perf_counter() - start
    report[label] = addon_support.projection_errors(result, model, points)
print(json.dumps({"max_error_px": report, "import_seconds": seconds,
                  "points": {"sample": len(sample_points), "awkward": len(random_points)}}))
