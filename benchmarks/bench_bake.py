"""Texture bake speed and quality: a 4096^2 atlas of a ~200k-triangle face from the two texture cameras.

    .venv/bin/python benchmarks/bench_bake.py [--resolution 4096] [--repeat 1] [--atlas both|xatlas|blender]

Runs in the `bpy` module's Python (Blender's), as the add-on would. Prints wall and process CPU
seconds per stage (UV atlas by Blender's Smart UV Project, the add-on's default, and/or xatlas;
atlas texel rasterisation, per-camera sampling, levelling, blending, filling; PNG/EXR writing),
the load average (the cores are shared: wall time = CPU time + waiting), and the quality figures
of each bake and atlas (share of the texture in charts, seam edges, coverage, PSNR of the numpy
re-projection into each camera, seam scores). The mesh is the
sample's face surface tessellated finer than its ground truth (448 x 224 grid instead of
360 x 180); the photos are the sample's undistorted workspace images.
"""
from __future__ import annotations

import argparse
import os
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
from blender_addon.texturing.bake import bake, texel_size  # noqa: E402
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


def load() -> str:
    """The 1, 5 and 15 minute load averages: the machine's cores are shared with other jobs."""
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=1, help="bake runs per atlas (the atlas is made once)")
    ap.add_argument("--atlas", choices=("both", "xatlas", "blender"), default="both")
    args = ap.parse_args()
    print(f"== {os.cpu_count()} cores; load average (1/5/15 min) at start: {load()}")
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        ws = import_rig(SAMPLE, Path(tmp) / "ws").workspace
        print(f"== sample workspace (import_rig, not part of the bake): {time.perf_counter() - t:.1f} s; load {load()}")
        v, f = fine_face()
        cams = load_cameras(ws, role="texture")
        t = time.perf_counter()
        photos = [read_photo(c) for c in cams]
        print(f"== mesh {len(v)} vertices, {len(f)} triangles; cameras {[c.name for c in cams]}; "
              f"photos read in {time.perf_counter() - t:.2f} s; load {load()}")
        kinds = ("blender", "xatlas") if args.atlas == "both" else (args.atlas,)
        for kind in kinds:
            t, c = time.perf_counter(), time.process_time()
            atlas = make_uv(kind, v, f, AtlasOptions(resolution=args.resolution))
            t_atlas, c_atlas = time.perf_counter() - t, time.process_time() - c
            print(f"== [{kind}] UV atlas: {t_atlas:.2f} s, CPU {c_atlas:.2f} s ({len(atlas.uv)} atlas vertices); "
                  f"load {load()}")
            for run in range(args.repeat):
                t0, c0 = time.perf_counter(), time.process_time()
                surface = rasterize_atlas(atlas, v, f)
                t_raster, c_raster = time.perf_counter() - t0, time.process_time() - c0
                result = bake(v, f, surface, cams, photos)
                t_bake, cpu = time.perf_counter() - t0, time.process_time() - c0
                wall = {"UV atlas": t_atlas, "atlas texels": t_raster, **result.stats["seconds"]}
                cpu_stages = {"UV atlas": c_atlas, "atlas texels": c_raster, **result.stats["cpu_seconds"]}
                print(f"== [{kind}] bake run {run + 1}: {args.resolution}^2, {len(surface.pixel)} chart texels: "
                      f"{t_bake + t_atlas:.2f} s wall with the atlas ({t_bake:.2f} s texel rasterisation + bake), "
                      f"process CPU {cpu + c_atlas:.2f} s ({cpu:.2f} s); load {load()}")
                print(f"   {'stage':<14} {'wall s':>7} {'CPU s':>7}")
                for name in wall:
                    print(f"   {name:<14} {wall[name]:7.2f} {cpu_stages[name]:7.2f}")
            t = time.perf_counter()
            write_texture(Path(tmp) / "albedo.png", result.image)
            t_png = time.perf_counter() - t
            t = time.perf_counter()
            write_texture(Path(tmp) / "albedo.exr", result.image)
            print(f"== [{kind}] write PNG 8-bit sRGB {t_png:.2f} s, EXR float {time.perf_counter() - t:.2f} s; "
                  f"load {load()}")
            t = time.perf_counter()
            q = quality_report(cams, photos, v, f, atlas, result)
            print(f"== [{kind}] quality report in {time.perf_counter() - t:.2f} s; load {load()}")
            st = result.stats
            print(f"   atlas: {st['atlas_utilisation']:.3f} of the texture in charts, {q['seams']['seam_edges']} "
                  f"seam edges (of {len(f) * 3 // 2}), texel size {texel_size(surface):.4f} mm")
            print(f"   textured {st['textured_fraction']:.4f} of chart texels; visible per camera:",
                  {k: round(c["visible_fraction"], 4) for k, c in st["cameras"].items()})
            print("   numpy re-projection PSNR (sRGB, dB):", q["psnr_db"])
            print("   camera disagreement (linear):", st["camera_disagreement"])
            print("   seams:", {k: (round(x, 6) if isinstance(x, float) else x) for k, x in q["seams"].items()})
    print(f"== load average at the end: {load()}")


def make_uv(kind: str, v: np.ndarray, f: np.ndarray, options: AtlasOptions):
    if kind == "xatlas":
        return make_atlas(v, f, options)
    import bpy

    from blender_addon.blender.uv import smart_uv_atlas

    bpy.ops.wm.read_factory_settings(use_empty=True)
    return smart_uv_atlas(v, f, options)

if __name__ == "__main__":
    main()
