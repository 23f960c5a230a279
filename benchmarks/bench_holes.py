"""Hole filling, cleanup and smoothing (issue 8): the numbers, printed.

    .venv/bin/python benchmarks/bench_holes.py [--skip-large]

1. The sample's ground-truth head, cropped to its front (an open face scan with one outer
   border), with round holes punched 2-15 mm across: per hole size the mean distance of the
   filled surface to the original surface, the share of new triangles whose smallest angle is at
   least 20 degrees, and new edge lengths relative to the hole boundary's mean edge; with the rims
   kept as they are and with the rim edits (geometry/rim.py: merges, splits and trims), what they did.
2. Taubin smoothing of a noisy icosphere: noise reduction and volume change.
3. A 200k-triangle face scan with 50 holes: time to find and fill them all.
The scenarios are samples/holes.py's (the tests use them too).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from clock import load, timed  # noqa: E402
from blender_addon.geometry import (HoleOptions, clean_mesh, fill_holes, find_boundary_loops, shapes, smooth,  # noqa: E402
                                    topology)
from samples.holes import (fill_truth, hole_metrics, large_scan_with_holes, noisy_sphere,  # noqa: E402
                          poisson_face_scan, punched_face_scan, sphere_rms)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-large", action="store_true", help="skip the 200k-triangle timing")
    args = parser.parse_args()

    print(f"== {load()} (the machine is shared: times at high load are indicative)")
    for scan in ("grid", "poisson"):
        what = {"grid": "the sample's true mesh (regular grid)",
                "poisson": "a Poisson mesh of the true surface (uneven triangles, as a reconstruction's)"}[scan]
        print(f"1. {what}, holes punched 2-15 mm")
        v0, f0, punched, centres, diameters = punched_face_scan(scan)
        for edit in (False, True):
            t, c = time.perf_counter(), time.process_time()
            v, f, report = fill_holes(v0, punched, HoleOptions(edit_rims=edit))
            elapsed, cpu = time.perf_counter() - t, time.process_time() - c
            if not edit:  # the fill that keeps the rim as it is, for comparison
                _, kept = fill_truth(v, f, punched, report, centres, diameters)
                print(f"   rims kept as they are: {100 * kept['all_ge_20']:.1f} % of new triangles with every angle "
                      f">= 20 deg, smallest {kept['min_angle']:.1f} deg, mean signed {kept['fill_signed']:+.4f} mm, "
                      f"ratio {kept['ratio']:.2f}; smallest rim corner {kept['rim_corner_min']:.1f} deg")
        loops_left = find_boundary_loops(f, len(v))
        print(f"   scan: {len(v0)} vertices, {len(f0)} triangles; {report.summary().splitlines()[0]}")
        print(f"   boundary loops after filling: {len(loops_left)} (outer border); fill time {timed(elapsed, cpu)}; "
              f"patches: {sum(h.method == 'planar' for h in report.filled)} planar, "
              f"{sum(h.method == 'spatial' for h in report.filled)} spatial")
        rows = hole_metrics(v0, f0, punched, v, f, report, centres, diameters)
        truth_rows, totals = fill_truth(v, f, punched, report, centres, diameters)
        print("   diameter  new tris  to scan: mean   max   | to true surface: signed  |fill|  |scan around|  ratio"
              "  tris<20deg  min angle")
        for r, tr in zip(rows, truth_rows):
            if not r["filled"]:
                print(f"   {r['diameter']:5.1f} mm   NOT FILLED")
                continue
            print(f"   {r['diameter']:5.1f} mm  {r['new_faces']:8d}  {r['mean_distance']:7.4f} {r['max_distance']:6.3f} mm"
                  f"  {tr['fill_signed']:+8.4f} {tr['fill_abs']:7.4f} {tr['ring_abs']:8.4f} mm  {tr['ratio']:6.2f}"
                  f"  {100 * tr['under_20']:7.1f} %  {tr['min_angle']:6.1f} deg")
        print(f"   all fills against the true surface: mean signed {totals['fill_signed']:+.4f} mm (target within "
              f"+-0.01; {100 * totals['inside']:.0f} % of fill points inside), mean |error| {totals['fill_abs']:.4f} mm "
              f"= {totals['ratio']:.2f} x the scan's around the holes ({totals['ring_abs']:.4f} mm; target <= 1.5)")
        print(f"   new triangles (the fill's and the {totals.get('edited_faces', 0)} faces rim edits changed or cut): "
              f"{100 * totals['all_ge_20']:.1f} % with every angle >= 20 deg (target >= 99 %), "
              f"smallest angle {totals['min_angle']:.1f} deg (target >= 10); the fill's alone "
              f"{100 * totals['fill_only_ge_20']:.1f} %, {totals['fill_only_min_angle']:.1f} deg")
        rim = report.rim
        edited = f[:report.filled[0].first_face] if report.filled else f
        pieces = edited[np.isin(rim.face_source(), rim.piece_of)]
        piece_angles = topology.triangle_min_angles(v, pieces) if len(pieces) else np.zeros(0)
        print(f"   rim edits: {len(rim.split_t)} split vertices on {len(np.unique(rim.piece_of))} faces "
              f"(pieces: {len(pieces)}, smallest angle {piece_angles.min() if len(pieces) else float('nan'):.1f} deg; "
              f"the scan's own smallest {topology.triangle_min_angles(v0, punched).min():.1f} deg), "
              f"{len(rim.merged)} merges, {len(rim.trimmed)} vertices trimmed; {len(rim.removed_faces)} faces removed, "
              f"moved corners at most {rim.surface_change_mm:.4f} mm off their faces' planes")
        print(f"   what the edited rims allow: smallest rim corner {totals['rim_corner_min']:.1f} deg; "
              f"{totals['forced_under_20']} new triangles sit in rim corners under 20 deg "
              f"(at most {100 * (1 - totals['forced_under_20'] / totals['new_faces']):.1f} % can reach 20)")

    print("2. Taubin smoothing of a noisy icosphere (radius 50 mm, noise 0.5 mm along normals)")
    clean, noisy, faces = noisy_sphere()
    v_clean = shapes.signed_volume(clean, faces)
    for label, kwargs in [("taubin x10", dict(method="taubin", iterations=10)), ("preset 0", dict(preset=0)),
                          ("preset 2", dict(preset=2)), ("laplacian x10", dict(method="laplacian", iterations=10))]:
        out, _ = smooth(noisy, faces, **kwargs)
        reduction = 1 - sphere_rms(out, 50.0) / sphere_rms(noisy, 50.0)
        volume = shapes.signed_volume(out, faces) / shapes.signed_volume(noisy, faces) - 1
        print(f"   {label:14s} noise RMS {sphere_rms(noisy, 50.0):.3f} -> {sphere_rms(out, 50.0):.3f} mm "
              f"(reduction {100 * reduction:.1f} %), volume change {100 * volume:+.3f} % "
              f"(vs clean {100 * (shapes.signed_volume(out, faces) / v_clean - 1):+.3f} %)")

    from blender_addon.geometry.smoothing import vertex_normals

    print("   on a clean Poisson mesh of the true face: how far vertices slide along the surface (target <= 0.05 mm)")
    pv, pf = poisson_face_scan()
    pn = vertex_normals(pv, pf)
    for preset in (0, 2):
        for normal_only in (True, False):
            out, _ = smooth(pv, pf, preset=preset, normal_only=normal_only)
            d = out - pv
            slide = np.linalg.norm(d - pn * np.einsum("ij,ij->i", d, pn)[:, None], axis=1)
            label = "along normals" if normal_only else "umbrella (old)"
            print(f"   preset {preset} {label:15s} tangential drift mean {slide.mean():.4f} mm, max {slide.max():.4f} mm")

    if args.skip_large:
        return
    print("3. large scan with 50 holes (timings measured on a shared, loaded 2-core machine)")
    v, f = large_scan_with_holes()
    for label, fn in [("clean_mesh", lambda: clean_mesh(v, f)), ("fill_holes", lambda: fill_holes(v, f)),
                      ("smooth preset 0", lambda: smooth(v, f, preset=0))]:
        times = []
        for _ in range(3):
            t, c = time.perf_counter(), time.process_time()
            result = fn()
            times.append((time.perf_counter() - t, time.process_time() - c))
        extra = ""
        if label == "fill_holes":
            _, f2, rep = result
            extra = (f"; {rep.holes_found} holes found, {len(rep.filled)} filled, "
                     f"loops left {len(find_boundary_loops(f2))}")
        print(f"   {label:16s} {len(f)} triangles: best {timed(*min(times))}; runs "
              + ", ".join(f"{w:.2f}" for w, _ in times) + " s" + extra)


if __name__ == "__main__":
    main()
