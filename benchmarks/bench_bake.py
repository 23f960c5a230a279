"""Texture bake speed and quality: a 4096^2 atlas of a ~200k-triangle face from the two texture cameras.

    .venv/bin/python benchmarks/bench_bake.py [--resolution 4096] [--repeat 1]

Prints seconds per stage (xatlas parametrisation, atlas texel rasterisation, per-camera
sampling, levelling, blending, filling, PNG/EXR writing) and the quality figures of the bake
(coverage, PSNR of the numpy re-projection into each camera, seam scores). The mesh is the
sample's face surface tessellated finer than its ground truth (448 x 224 grid instead of
360 x 180); the photos are the sample's undistorted workspace images.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from blender_addon.export.images import write_texture  # noqa: E402
from blender_addon.texturing import (AtlasOptions, load_cameras, make_atlas, quality_report,  # noqa: E402
                                     rasterize_atlas, read_photo)
from blender_addon.texturing.bake import bake  # noqa: E402
from colmap_bridge import import_rig  # noqa: E402
from samples.generator import subjects  # noqa: E402

SAMPLE = REPO / "samples" / "face_rig"


def fine_face(n_theta: int = 224, n_phi: int = 448) -> tuple[np.ndarray, np.ndarray]:
    """The sample's face on a finer latitude/longitude grid (the generator's own displacement)."""
    coarse = subjects.sphere_grid
    subjects.sphere_grid = lambda *_: coarse(n_theta, n_phi)
    try:
        return subjects.face()
    finally:
        subjects.sphere_grid = coarse


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=1, help="bake runs (the atlas is made once)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        ws = import_rig(SAMPLE, Path(tmp) / "ws").workspace
        print(f"== sample workspace (import_rig, not part of the bake): {time.perf_counter() - t:.1f} s")
        v, f = fine_face()
        cams = load_cameras(ws, role="texture")
        t = time.perf_counter()
        photos = [read_photo(c) for c in cams]
        print(f"== mesh {len(v)} vertices, {len(f)} triangles; cameras {[c.name for c in cams]}; "
              f"photos read in {time.perf_counter() - t:.2f} s")
        t = time.perf_counter()
        atlas = make_atlas(v, f, AtlasOptions(resolution=args.resolution))
        t_atlas = time.perf_counter() - t
        print(f"== xatlas parametrisation + packing: {t_atlas:.2f} s ({len(atlas.uv)} atlas vertices)")
        for run in range(args.repeat):
            t0 = time.perf_counter()
            surface = rasterize_atlas(atlas, v, f)
            t_raster = time.perf_counter() - t0
            result = bake(v, f, surface, cams, photos)
            t_bake = time.perf_counter() - t0
            stages = {"atlas texels": round(t_raster, 2), **{k: round(s, 2) for k, s in result.stats["seconds"].items()}}
            print(f"== bake run {run + 1}: {args.resolution}^2, {len(surface.pixel)} chart texels: "
                  f"{t_bake:.2f} s (texel rasterisation + bake), {t_bake + t_atlas:.2f} s with xatlas")
            print("   per stage (s):", json.dumps(stages))
        t = time.perf_counter()
        write_texture(Path(tmp) / "albedo.png", result.image)
        t_png = time.perf_counter() - t
        t = time.perf_counter()
        write_texture(Path(tmp) / "albedo.exr", result.image)
        print(f"== write PNG 8-bit sRGB {t_png:.2f} s, EXR float {time.perf_counter() - t:.2f} s")
        t = time.perf_counter()
        q = quality_report(cams, photos, v, f, atlas, result)
        print(f"== quality report in {time.perf_counter() - t:.2f} s")
        s = result.stats
        print(f"   textured {s['textured_fraction']:.4f} of chart texels; visible per camera:",
              {k: round(c["visible_fraction"], 4) for k, c in s["cameras"].items()})
        print("   numpy re-projection PSNR (sRGB, dB):", q["psnr_db"])
        print("   camera disagreement (linear):", s["camera_disagreement"])
        print("   seams:", {k: (round(x, 6) if isinstance(x, float) else x) for k, x in q["seams"].items()})


if __name__ == "__main__":
    main()
