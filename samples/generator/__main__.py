"""python -m samples.generator OUT [options]: write a sample rig capture with ground truth."""
import argparse
import dataclasses
import json
import sys
import time

from .generate import SampleSettings, generate
from .subjects import SUBJECTS


def main(argv=None) -> int:
    d = SampleSettings()
    p = argparse.ArgumentParser(prog="python -m samples.generator", description=__doc__)
    p.add_argument("out")
    p.add_argument("--subject", choices=list(SUBJECTS), default=d.subject)
    p.add_argument("--frames", type=int, default=d.frames)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--width", type=int, default=d.width)
    p.add_argument("--height", type=int, default=d.height)
    p.add_argument("--format", dest="image_format", choices=["bmp", "png", "tif"], default=d.image_format)
    p.add_argument("--samples", type=int, default=d.samples, help="Cycles anti-aliasing samples")
    p.add_argument("--textureless", action="store_true", help="uniform albedo, projectors without speckle")
    p.add_argument("--no-render", action="store_true", help="calibration and ground truth only")
    p.add_argument("--ground-truth", help="write ground truth here instead of OUT/ground_truth")
    p.add_argument("--renderer", choices=["cycles", "raster"], default=d.renderer)
    p.add_argument("--albedo", choices=["vertex", "detailed"], default=d.albedo,
                   help="colour cameras' albedo: smooth per vertex, or detailed skin (ground_truth/texture.json)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=JSON",
                   help="any other setting, e.g. --set distance_mm=1050 --set principal_offset_px=[20,-12]")
    a = p.parse_args(argv)
    extra = {}
    fields = {f.name for f in dataclasses.fields(SampleSettings)}
    for item in a.set:
        key, _, value = item.partition("=")
        if key not in fields:
            p.error(f"--set {item}: unknown field {key!r}, expected one of {', '.join(sorted(fields))}")
        try:
            extra[key] = json.loads(value)
        except json.JSONDecodeError:
            p.error(f"--set {item}: the value must be JSON (a number, null, [x, y])")
    s = SampleSettings(subject=a.subject, frames=a.frames, seed=a.seed, width=a.width, height=a.height,
                       image_format=a.image_format, samples=a.samples, renderer=a.renderer,
                       textureless=a.textureless, albedo=extra.pop("albedo", a.albedo), **extra)
    t = time.perf_counter()
    out = generate(a.out, s, render=not a.no_render, ground_truth_dir=a.ground_truth)
    print(f"wrote {out} in {time.perf_counter() - t:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
