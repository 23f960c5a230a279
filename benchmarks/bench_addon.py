"""Blender add-on accuracy and cost: camera projection error against pycolmap, silhouette IoU of a
Cycles render of the true mesh against the undistorted photos, import and render times.

    .venv/bin/python benchmarks/bench_addon.py

Each measurement runs in its own Python process with the bpy module (Blender is once per process).
"""
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from clock import Clock, load  # noqa: E402
from tests.fixtures import addon_support  # noqa: E402


def main() -> None:
    print(f"== {load()} at start (the machine is shared: times at high load are indicative)")
    with tempfile.TemporaryDirectory() as tmp:
        with Clock() as projection_clock:
            projection = addon_support.run_script("projection.py", Path(tmp) / "models")
        with Clock() as render_clock:
            render = addon_support.run_script("silhouette.py", addon_support.sample_output(), Path(tmp) / "renders")
    print("Camera projection, max |Blender - pycolmap| (px):")
    for label, errors in projection["max_error_px"].items():
        print(f"  {label:12s} " + "  ".join(f"{name} {error:.2e}" for name, error in errors.items()))
    print(f"  points projected: {projection['points']}")
    print("Import time (s): " + "  ".join(f"{k} {v:.2f}" for k, v in projection["import_seconds"].items())
          + f"  (load {projection_clock.load:.1f})")
    print("Silhouette IoU, Cycles render of the true mesh vs the undistorted photo:")
    print("  " + "  ".join(f"{name} {iou:.4f}" for name, iou in render["iou"].items()))
    print("  best whole-pixel shift of the render: " + json.dumps(render["best_shift_px"]))
    print(f"Fused points from 1C: {render['points_pixels']} pixels, {render['points_inside_photo_silhouette']:.4f} "
          f"inside the photo silhouette, median colour error {render['points_median_colour_error']:.1f} levels, "
          f"coverage {render['points_coverage_of_silhouette']:.3f}")
    print(f"Cycles render per camera, max (s): {render['render_seconds_max']:.2f}, load {render_clock.load:.1f}")
    print(f"Processes: projection {projection_clock}; render {render_clock}")


if __name__ == "__main__":
    main()
