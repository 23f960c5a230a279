"""Texture quality against the true albedo (issue 20): how close a bake comes to the surface's real
colour, where one or several cameras see it, and how sharp it stays.

    .venv/bin/python benchmarks/bench_texture_quality.py [--scenes sample issue ...] [--scale 1.0]
        [--resolution N] [--linear]

Each scene is a capture generated with the detailed albedo (samples/generator/albedo.py: pores,
freckles, eyebrow and hair strands, a hair-line, the lips' edge, under the generator's key light):
"sample" is the committed sample's subject and rig, the other names the benchmark matrix's variants
(samples/matrix.py), all rendered by the raster renderer at ``--scale`` times the full image size
(1280 x 1024; the albedo's features scaled with the pixels). The capture goes the real way: its raw,
distorted colour images through the bridge's import (COLMAP undistortion, the texture images
rewarped with Lanczos) into the add-on's bake on the true mesh (xatlas atlas of
``--resolution`` texels per side, default 4096 x scale), default options. "standin" is the earlier
scene: the sample's mesh and undistorted texture cameras photographing the albedo directly under
even light (no distortion, no undistortion). Figures:

- PSNR (sRGB, 8-bit scale) of the baked texture against the truth (ground_truth/texture.json: the
  colour every camera sees) at every atlas texel's surface point, over the surface a texture camera
  sees within 60 deg of its view direction (target >= 42 dB), and over the surface only one camera
  sees (target >= 38 dB); the first also split by how many cameras see the point within 60 deg. "Seen" is judged independently of the add-on: the bridge's z-buffer shows
  the point's triangle (or one touching it) at its pixel, and the point faces the camera. The same
  two figures in the cameras' pixels (the bake rendered into each camera against the truth at the
  pixels' surface points).
- what bounds them: each undistorted photo's PSNR against the truth (within 60 deg), and each raw
  photo's at its own pixel centres (no resampling), split into the pixels' box filter and the
  noise with 8-bit rounding.
- sharpness: gradient energy of the baked model re-rendered into each camera over that of the
  camera's photo, inside the subject (target >= 0.9): blur shows here, not only misregistration.
- the share of the surface no camera sees that the bake leaves unmarked (it must be 0: those
  texels are filled and marked in the source map).

The scenes and their scorer live in tests/fixtures/texture_quality.py (the test runs them at reduced sizes).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from blender_addon.texturing.bake import BakeOptions  # noqa: E402
from tests.fixtures.texture_quality import TARGETS, capture_scene, raw_photo_bounds, standin_scene  # noqa: E402


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    from samples.matrix import VARIANTS, ensure_variant

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["sample"], help=f"standin, {', '.join(VARIANTS)}")
    ap.add_argument("--scale", type=float, default=1.0, help="capture image size factor (1: 1280 x 1024)")
    ap.add_argument("--resolution", type=int, help="atlas texels per side (default 4096 x scale)")
    ap.add_argument("--linear", action="store_true", help="also bake with bilinear photo look-ups")
    args = ap.parse_args()
    resolution = args.resolution or int(round(4096 * args.scale))
    for name in args.scenes:
        print(f"== {name}: cameras x{args.scale}, atlas {resolution}^2; load average {load()}")
        t, c = time.perf_counter(), time.process_time()
        bounds = None
        if name == "standin":
            scene = standin_scene(args.scale, 1.0 / args.scale, resolution)
        else:
            capture = ensure_variant(name, args.scale, albedo="detailed")
            scene = capture_scene(capture, resolution)
            bounds = raw_photo_bounds(capture)
        print(f"scene (capture, import, atlas, true visibility): {time.perf_counter() - t:.1f} s wall, "
              f"{time.process_time() - c:.1f} s CPU; load {load()}")
        for interpolation in ("cubic", "linear") if args.linear else ("cubic",):
            t, c = time.perf_counter(), time.process_time()
            result = scene.bake(BakeOptions(interpolation=interpolation))
            print(f"bake ({interpolation} photo look-ups{', the default' if interpolation == 'cubic' else ''}): "
                  f"{time.perf_counter() - t:.1f} s wall, {time.process_time() - c:.1f} s CPU; load {load()}")
            report(scene.score(result), bounds)


def report(figures: dict, bounds: dict | None = None) -> None:
    print(f"texels {figures['texels']}: seen within 60 deg {figures['seen_within_60']}, by one camera only "
          f"{figures['one_camera']}, by none {figures['unseen']}")
    for key, label in (("psnr_seen_60", "PSNR where a camera sees within 60 deg"),
                       ("psnr_one_camera", "PSNR where one camera only sees"), ("psnr_seen_any", "PSNR where seen")):
        target = f" (target >= {TARGETS[key]:.0f})" if key in TARGETS else ""
        print(f"  {label:42s} {figures[key]:6.2f} dB{target}")
    print("  by cameras seeing within 60 deg: " + ", ".join(
        f"{k}: {v['psnr']:.2f} dB ({v['texels']} texels)" for k, v in figures["psnr_by_cameras_within_60"].items()))
    pix = figures["in_camera_pixels"]
    print(f"  the same, rendered into the cameras ({pix['pixels_seen_60']} / {pix['pixels_one_camera']} pixels): "
          f"{pix['psnr_seen_60']:.2f} dB within 60 deg, {pix['psnr_one_camera']:.2f} dB where only that camera sees")
    print(f"  worst 1 % of texels seen within 60 deg carry {100 * figures['error_share_worst_1pct']:.0f} % of "
          "the squared error")
    print(f"  unseen texels not marked as filled: {100 * figures['unseen_not_marked']:.2f} %")
    for name in figures["sharpness"]:
        print(f"  camera {name}: sharpness (gradient energy, render / photo) {figures['sharpness'][name]:.3f} "
              f"(target >= {TARGETS['sharpness']}), re-render vs photo {figures['psnr_render_vs_photo'][name]:.2f} dB, "
              f"the (undistorted) photo itself vs the truth {figures['psnr_photo_vs_truth'][name]:.2f} dB (within 60 "
              "deg: what a bake from it can reach)")
        if bounds is not None:
            b = bounds[name]
            print(f"    raw photo vs the truth at its own pixel centres {b['photo_vs_truth']:.2f} dB (its pixels' box "
                  f"filter alone {b['box_vs_truth']:.2f} dB, noise and 8 bits alone {b['photo_vs_box']:.2f} dB)")


if __name__ == "__main__":
    main()
