"""The accuracy matrix (issue 16): every stage's figures against ground truth on face captures that
are not the sample, and where the surface is lost.

    .venv/bin/python benchmarks/bench_matrix.py [--scale 0.5] [--variants issue,dark_skin] [--json out.json]

Variants are in samples/matrix.py, generated on demand (raster renderer) and cached under
build/matrix/. ``--scale`` shrinks images and focal length together (a reduced-size run on a
busy machine; the targets are for full size). Printed per variant: PatchMatch depth median /
valid within 1 mm / > 2 mm over surface two stereo cameras see; seed-and-grow median /
coverage within 1 mm over surface its pair sees; fused cloud accuracy mean / completeness
within 1 mm / F1 at 0.5 mm; mesh accuracy mean / completeness within 1 mm; seconds per frame
(the pipeline's stages without the report) and the load average; then each target's margin
and the completeness waterfall (matchers -> fusion -> cleanup -> mesh).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from colmap_bridge import atomic  # noqa: E402
from colmap_bridge.pipeline import ReconstructOptions  # noqa: E402
from colmap_bridge.report.build import ReportOptions  # noqa: E402
from samples.matrix import DEFAULT_CACHE, REPORT_SPACING_MM, TARGETS, VARIANTS, margins, run_variant  # noqa: E402

COLUMNS = [("pm_median_mm", "PM med", "{:.3f}"), ("pm_within_1mm_pct", "PM<=1", "{:.1f}"),
           ("pm_over_2mm_pct", "PM>2", "{:.2f}"), ("sg_median_mm", "SG med", "{:.3f}"),
           ("sg_within_1mm_pct", "SG<=1", "{:.1f}"), ("fused_accuracy_mm", "F acc", "{:.3f}"),
           ("fused_completeness_1mm_pct", "F cmp1", "{:.1f}"), ("fused_f1_05_pct", "F F1.5", "{:.1f}"),
           ("mesh_accuracy_mm", "M acc", "{:.3f}"), ("mesh_completeness_1mm_pct", "M cmp1", "{:.1f}")]


def _fmt(fmt: str, value) -> str:
    return "-" if value is None else fmt.format(value)


def print_table(rows: list[dict]) -> None:
    head = f"{'variant':<15}" + "".join(f"{label:>8}" for _, label, _ in COLUMNS) + f"{'s/frame':>9}{'load':>6}"
    print(head)
    print("-" * len(head))
    for r in rows:
        f = r["figures"]
        print(f"{r['variant']:<15}" + "".join(f"{_fmt(fmt, f[key]):>8}" for key, _, fmt in COLUMNS)
              + f"{r['seconds_per_frame']:9.1f}{max(r['load']):6.1f}")
    print(f"{'target':<15}" + "".join(f"{TARGETS[key][0] + format(TARGETS[key][1], 'g'):>8}" for key, _, _ in COLUMNS)
          + f"{'<=60':>9}")


def print_margins(rows: list[dict]) -> None:
    print("\nmargins to the targets (positive: met; mm or percentage points)")
    for r in rows:
        m = margins(r["figures"])
        missed = [k for k, v in m.items() if v < 0]
        print(f"  {r['variant']:<15}" + "".join(f"{_fmt('{:+.3g}', m.get(key)):>8}" for key, _, _ in COLUMNS)
              + f"   missed: {', '.join(missed) or 'none'}")


def print_waterfall(rows: list[dict]) -> None:
    print("\ncompleteness within 1 mm of the truth after each stage (% of truth two stereo cameras see);"
          " lost = had it before, not after; by the stereo cameras that see the truth")
    for r in rows:
        w = r["waterfall"]["stages"]
        groups = [g for g in w["mesh"] if g.startswith("seen_by_")]
        print(f"  {r['variant']} ({r['waterfall']['gt_samples']} truth samples)")
        for stage, row in w.items():
            lost = f"lost {row['lost_pct']:5.2f} gained {row['gained_pct']:5.2f}" if "lost_pct" in row else " " * 24
            by = "  ".join(f"{g.replace('seen_by_', '').replace('_stereo_cameras', ' cams')} {row.get(g, 0):5.1f}"
                           for g in groups)
            print(f"    {stage:<20} {row['all']:6.2f}   {lost}   {by}")
        fg = r["foreground"]
        if fg:
            meshed = [c.get("meshed_pct_of_foreground", 0) for c in fg.values()]
            matched = [c.get("matched_pct_of_foreground", 0) for c in fg.values()]
            print(f"    no-truth view: foreground matched {min(matched):.1f}-{max(matched):.1f} %, meshed "
                  f"{min(meshed):.1f}-{max(meshed):.1f} % per image")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scale", type=float, default=1.0, help="image size and focal length factor (1 = full size)")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--cache", default=str(DEFAULT_CACHE))
    ap.add_argument("--json", help="write every figure here too (after each variant)")
    ap.add_argument("--report-spacing", type=float, default=REPORT_SPACING_MM,
                    help="truth and mesh sampling of the scores, mm (0.5 on a busy machine: the scoring dominates)")
    args = ap.parse_args()
    names = [n.strip() for n in args.variants.split(",") if n.strip()]
    print(f"cpus {os.cpu_count()}, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}; "
          f"scale {args.scale:g} ({round(1280 * args.scale)} x {round(1024 * args.scale)} px)")
    for n in names:
        print(f"  {n:<15} {VARIANTS[n][0]}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in names:
            options = ReconstructOptions(report=ReportOptions(sample_spacing_mm=args.report_spacing))
            rows.append(run_variant(n, Path(tmp) / n, scale=args.scale, cache=args.cache, options=options))
            print(f"  ... {n}: {rows[-1]['seconds_per_frame']:.1f} s, load {rows[-1]['load'][1]:.1f}", flush=True)
            print_table(rows[-1:])
            if args.json:
                atomic.write_text(args.json, json.dumps(rows, indent=1) + "\n")
    print()
    print_table(rows)
    print_margins(rows)
    print_waterfall(rows)


if __name__ == "__main__":
    main()
