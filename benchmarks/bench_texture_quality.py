"""Texture quality against the true albedo (issue 20): how close a bake comes to the surface's real
colour, where one or several cameras see it, and how sharp it stays.

    .venv/bin/python benchmarks/bench_texture_quality.py [--resolution 4096] [--scale 1.0] [--cameras 1.0]

The subject is the sample's true face mesh seen by the sample's two texture cameras. Until the
sample's own photos carry a detailed albedo with a ground-truth look-up (samples/generator,
issue 20 item 2), the photos are rendered here from a stand-in albedo with that detail --
pores, freckles, eyebrow and hair strands, a hair-line, the lips' edge -- under even light
(emission = albedo, as the generator's colour cameras see it): each pixel the mean of 3 x 3 ray
hits on the true mesh, sRGB-encoded with 1 DN of noise. The bake runs on those photos with
default options, and is scored three ways:

- PSNR (sRGB, 8-bit scale) of the baked texture against the true albedo at every atlas texel's
  surface point, over the surface a texture camera sees within 60 deg of its view direction
  (target >= 42 dB), and over the surface only one camera sees (target >= 38 dB). "Seen" is
  judged independently of the add-on: the bridge's z-buffer shows the point's triangle (or one
  touching it) at its pixel, and the point faces the camera (true outward normal). The same two
  figures in the cameras' pixels (the bake rendered into each camera against the truth at the
  pixels' surface points), and each photo's own PSNR against the truth: what a bake can reach.
- sharpness: gradient energy of the baked model re-rendered into each camera over that of the
  camera's photo, inside the subject (target >= 0.9): blur shows here, not only misregistration.
- the share of the surface no camera sees that the bake leaves unmarked (it must be 0: those
  texels are filled and marked in the source map).

The scene and its scorer live in tests/fixtures/texture_quality.py (the test runs them at reduced sizes).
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
from tests.fixtures.texture_quality import TARGETS, standin_scene  # noqa: E402


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=4096, help="atlas texels per side")
    ap.add_argument("--cameras", type=float, default=1.0, help="camera image size factor (1: the sample's)")
    ap.add_argument("--detail", type=float, default=1.0, help="size factor of the albedo's fine features")
    args = ap.parse_args()
    print(f"load average {load()}; stand-in albedo (detail x{args.detail}), cameras x{args.cameras}, "
          f"atlas {args.resolution}^2")
    t, c = time.perf_counter(), time.process_time()
    scene = standin_scene(args.cameras, args.detail, args.resolution)
    print(f"scene (photos, atlas texels, true visibility): {time.perf_counter() - t:.1f} s wall, "
          f"{time.process_time() - c:.1f} s CPU; load {load()}")
    for interpolation in ("cubic", "linear"):
        t, c = time.perf_counter(), time.process_time()
        result = scene.bake(BakeOptions(interpolation=interpolation))
        print(f"bake ({interpolation} photo look-ups{', the default' if interpolation == 'cubic' else ''}): "
              f"{time.perf_counter() - t:.1f} s wall, {time.process_time() - c:.1f} s CPU; load {load()}")
        report(scene.score(result))


def report(figures: dict) -> None:
    print(f"texels {figures['texels']}: seen within 60 deg {figures['seen_within_60']}, by one camera only "
          f"{figures['one_camera']}, by none {figures['unseen']}")
    for key, label in (("psnr_seen_60", "PSNR where a camera sees within 60 deg"),
                       ("psnr_one_camera", "PSNR where one camera only sees"), ("psnr_seen_any", "PSNR where seen")):
        target = f" (target >= {TARGETS[key]:.0f})" if key in TARGETS else ""
        print(f"  {label:42s} {figures[key]:6.2f} dB{target}")
    pix = figures["in_camera_pixels"]
    print(f"  the same, rendered into the cameras ({pix['pixels_seen_60']} / {pix['pixels_one_camera']} pixels): "
          f"{pix['psnr_seen_60']:.2f} dB within 60 deg, {pix['psnr_one_camera']:.2f} dB where only that camera sees")
    print(f"  worst 1 % of texels seen within 60 deg carry {100 * figures['error_share_worst_1pct']:.0f} % of "
          "the squared error")
    print(f"  unseen texels not marked as filled: {100 * figures['unseen_not_marked']:.2f} %")
    for name in figures["sharpness"]:
        print(f"  camera {name}: sharpness (gradient energy, render / photo) {figures['sharpness'][name]:.3f} "
              f"(target >= {TARGETS['sharpness']}), re-render vs photo {figures['psnr_render_vs_photo'][name]:.2f} dB, "
              f"the photo itself vs the truth {figures['psnr_photo_vs_truth'][name]:.2f} dB (within 60 deg: "
              "what a bake from it can reach)")


if __name__ == "__main__":
    main()
