"""Seed-and-grow on the sample capture: seconds per pair, accuracy and coverage against ground
truth beside PatchMatch on the same pixels, and what each check removes.

    .venv/bin/python benchmarks/bench_seedgrow.py [--workspace WS] [--no-ablation]

Scored over the surface both cameras of a pair see (ground-truth pixels of the pair's first
camera whose surface point is visible to the second), in the first camera's depth map.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.clock import cpu_seconds, load  # noqa: E402
from colmap_bridge import import_rig  # noqa: E402
from colmap_bridge.workspace.maps import map_path, read_map  # noqa: E402
from colmap_bridge.evaluate.covisibility import covisible  # noqa: E402
from colmap_bridge.evaluate.metrics import score_depth  # noqa: E402
from colmap_bridge.evaluate.workspace_depth import workspace_ground_truth  # noqa: E402
from colmap_bridge.mvs.patchmatch import patch_match  # noqa: E402
from colmap_bridge.mvs.seedgrow import SeedGrowOptions, match_frame, seed_grow  # noqa: E402
from colmap_bridge.mvs.seedgrow.matcher import write_frame  # noqa: E402
from colmap_bridge.mvs.seedgrow.views import WorkspaceViews  # noqa: E402
from samples.generator.ground_truth import ensure_ground_truth  # noqa: E402

SAMPLE = REPO / "samples" / "face_rig"
TARGET_S = 4.0  # issue 17: one frame of two 1280x1024 pairs


def pair_masks(ws: Path, gt_mesh: Path) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """{first camera's image: (ground-truth depth, surface the pair's second camera sees, surface
    another pair sees too)}."""
    views = WorkspaceViews(ws)
    truth = workspace_ground_truth(ws, gt_mesh)
    out = {}
    for job in views.jobs():
        a, b = views.image_name(job.frame, job.ref), views.image_name(job.frame, job.tgt)
        cam, gt = truth[a]
        others = [truth[views.image_name(o.frame, c)] for o in views.jobs() if o.frame == job.frame and o != job
                  for c in (o.ref, o.tgt)]
        out[a] = (gt, covisible(cam, gt, [truth[b]]), covisible(cam, gt, others))
    return out


def score_kind(ws: Path, masks, kind: str):
    return {name: score_depth(read_map(map_path(ws, name, kind)), gt, mask=mask) for name, (gt, mask, _) in masks.items()}


def same_pixels(ws: Path, masks) -> dict[str, tuple[float, float, int]]:
    """Median |error| of seed-and-grow and of PatchMatch where both have a depth: (sg, pm, pixels)."""
    out = {}
    for name, (gt, mask, _) in masks.items():
        sg, pm = read_map(map_path(ws, name, "seedgrow")), read_map(map_path(ws, name, "geometric"))
        both = mask & (gt > 0) & (sg > 0) & (pm > 0)
        out[name] = (float(np.median(np.abs(sg - gt)[both])), float(np.median(np.abs(pm - gt)[both])), int(both.sum()))
    return out


def outliers(ws: Path, masks, states, mm: float = 1.0) -> tuple[int, int, int, int]:
    """Estimates off by more than mm and all estimates, over every pixel with ground truth and over
    the surface another pair sees too (where the cross-pair check applies)."""
    write_frame(ws, states)
    counts = np.zeros(4, int)
    for name, (gt, _, shared) in masks.items():
        depth = read_map(map_path(ws, name, "seedgrow"))
        est = (depth > 0) & (gt > 0)
        off = est & (np.abs(depth - gt) > mm)
        counts += [off.sum(), est.sum(), (off & shared).sum(), (est & shared).sum()]
    return tuple(int(c) for c in counts)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workspace", type=Path, help="an imported sample workspace to reuse (PatchMatch maps are made if missing)")
    ap.add_argument("--no-ablation", action="store_true")
    ap.add_argument("--runs", type=int, default=2, help="timed runs (the best is reported beside all of them)")
    args = ap.parse_args()
    import numba

    print(f"numba threads: {numba.get_num_threads()}")
    gt_mesh = ensure_ground_truth(SAMPLE) / "ground_truth" / "frame_000" / "mesh.ply"
    with tempfile.TemporaryDirectory() as tmp:
        ws = args.workspace or Path(tmp) / "ws"
        if not (ws / "workspace.json").is_file():
            import_rig(SAMPLE, ws)
        views = WorkspaceViews(ws)
        write_frame(ws, match_frame(views, "000"))  # compile the kernels outside the timings
        times, cpu, results = [], [], []
        for _ in range(args.runs):
            t0, c0 = time.perf_counter(), cpu_seconds()
            results.append(seed_grow(ws, force=True))
            times.append(time.perf_counter() - t0)
            cpu.append(cpu_seconds() - c0)
        best = int(np.argmin(times))
        result = results[best]
        pairs = len(result.pairs)
        print(f"\n== seed-and-grow, one frame of {pairs} pairs of 1280x1024, defaults, {load()}")
        print(f"  wall per frame {times[best]:.2f} s (runs: {', '.join(f'{t:.2f}' for t in times)}), "
              f"CPU {cpu[best]:.2f} s (all threads; load-independent: on an idle machine wall >= CPU / "
              f"{os.cpu_count()}); target <= {TARGET_S:.0f} s wall: {times[best] / TARGET_S:.2f}x the target "
              f"(CPU / cores {cpu[best] / os.cpu_count() / TARGET_S:.2f}x)")
        print("  where a frame's time goes (wall s, CPU s; growth runs in tiles on every core):")
        for part, (wall, c) in result.profiles["000"].items():
            print(f"    {part:<34} {wall:6.2f} {c:6.2f}")
        parts = result.profiles["000"].values()
        print(f"    {'sum of the parts':<34} {sum(p[0] for p in parts):6.2f} {sum(p[1] for p in parts):6.2f}"
              f"   (the rest of the wall: workspace open, frame record)")
        for label, st in result.pairs.items():
            print(f"  {label}: seeds {st['seeds']} of {st['seed_candidates']}, grown {st['grown']}, "
                  f"reverse band {st.get('reverse_band', 0)} px (grown {st.get('reverse_grown', 0)}), left-right removed "
                  f"{st.get('left_right_removed', 0)}, kept {st['points']}")
        if not all(map_path(ws, n, "geometric").is_file() for n in pair_masks_names(views)):
            patch_match(ws)
        masks = pair_masks(ws, gt_mesh)
        sg, pm = score_kind(ws, masks, "seedgrow"), score_kind(ws, masks, "geometric")
        print("\n  surface both cameras of a pair see   | seed-and-grow                     | PatchMatch (same pixels)")
        for name in masks:
            s, p = sg[name], pm[name]
            print(f"  {Path(name).stem:<16} {s.gt_pixels:>8} px | median {s.median_abs_mm:.4f} mm, covered "
                  f"{_covered(ws, name, masks, 'seedgrow'):5.1f} %, within 1 mm {s.valid_within_pct:5.1f} % | median "
                  f"{p.median_abs_mm:.4f} mm, covered {_covered(ws, name, masks, 'geometric'):5.1f} %, within 1 mm "
                  f"{p.valid_within_pct:5.1f} %")
        for name, (a, b, n) in same_pixels(ws, masks).items():
            print(f"  {Path(name).stem:<16} on the {n} pixels both matchers give: median seed-and-grow {a:.4f} mm, PatchMatch {b:.4f} mm")
        if args.no_ablation:
            return
        print("\n== what the checks remove (estimates off by > 1 mm among all estimates with ground truth)")
        for label, options in (("all checks", SeedGrowOptions()),
                               ("no cross-pair check", SeedGrowOptions(cross_check=False)),
                               ("no chi-squared test", SeedGrowOptions(chi2_check=False)),
                               ("neither", SeedGrowOptions(cross_check=False, chi2_check=False))):
            states = match_frame(views, "000", options)
            bad, total, bad2, total2 = outliers(ws, masks, states)
            print(f"  {label:<22} all surface: {bad:>6} of {total} ({100 * bad / max(total, 1):.3f} %) | "
                  f"surface both pairs see: {bad2:>5} of {total2} ({100 * bad2 / max(total2, 1):.3f} %)")
        seed_grow(ws, force=True)  # leave the default maps behind


def pair_masks_names(views: WorkspaceViews) -> list[str]:
    return [views.image_name(j.frame, c) for j in views.jobs() for c in (j.ref, j.tgt)]


def _covered(ws: Path, name: str, masks, kind: str) -> float:
    gt, mask, _ = masks[name]
    depth = read_map(map_path(ws, name, kind))
    m = mask & (gt > 0)
    return 100 * float(((depth > 0) & m).sum() / max(m.sum(), 1))


if __name__ == "__main__":
    main()
