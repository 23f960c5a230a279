"""CPU PatchMatch on the sample capture: seconds per image, where they go, and accuracy against ground truth.

    .venv/bin/python benchmarks/bench_patchmatch.py [--sizes -1,640] [--baseline TREE] [--dark] [--no-middlebury]

Accuracy counts ground-truth pixels seen by at least one other stereo camera (issue 4's measure).
Every time comes as wall and CPU seconds (all threads of the process): on a shared machine the
wall time swells with the load, the CPU time much less, so the load average is printed beside
them. ``--baseline TREE`` (a checkout of older code, e.g. ``git worktree add /tmp/base main``) runs
the same measurement with that code in the same run, so the ratio holds whatever the load.
The profile splits one image's CPU time by kernel, gives the cost per source view, and sets the
work it counted (arithmetic, memory traffic) against what two cores can do.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from contextlib import contextmanager
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
TREE = Path(os.environ.get("BENCH_PATCHMATCH_TREE", REPO))  # the code measured (see --baseline)
sys.path.insert(0, str(TREE))

from colmap_bridge import import_rig  # noqa: E402
from colmap_bridge.evaluate.workspace_depth import score_workspace_depth_maps  # noqa: E402
from colmap_bridge.mvs import kernel  # noqa: E402
from colmap_bridge.mvs import patchmatch as pm_module  # noqa: E402
from colmap_bridge.mvs.patchmatch import CpuPatchMatch, PatchMatchOptions, patch_match  # noqa: E402
from colmap_bridge.validation import size_or_none  # noqa: E402
from samples.generator.ground_truth import ensure_ground_truth  # noqa: E402

SAMPLE = TREE / "samples" / "face_rig"
PROFILED = "frame_000/STEREO_2A_000.png"
KERNELS = ("reference_stats", "initialise", "upsample_planes", "evaluate_all", "sweep", "polish", "consistent",
           "triangulation_ok", "geometric_errors")  # the last two: older code's filter
# arithmetic per window sample of the NCC (homography step and divide 6, bilinear 8, sums 5) and per
# hypothesis and source (homography 18, window corners 48, the NCC itself 5): counted from kernel.py
FLOP_PER_SAMPLE, FLOP_PER_NCC = 19, 71
FLOP_PER_CYCLE_SCALAR, FLOP_PER_CYCLE_AVX2 = 4, 16  # two FMA pipes: scalar doubles / 4-wide doubles


def load() -> str:
    return "load {:.1f} {:.1f} {:.1f}".format(*os.getloadavg())


class Clock:
    """Wall and CPU seconds per (image, pass, kernel), and the work ``sweep`` reports, collected by
    wrapping the kernel module's functions (what CpuPatchMatch calls) for the run."""

    def __init__(self):
        self.times = defaultdict(lambda: np.zeros(3))  # (wall, cpu, calls)
        self.work = defaultdict(lambda: np.zeros(4, dtype=np.int64))
        self.active = {}
        self.stack = []

    @contextmanager
    def running(self):
        saved = {k: getattr(kernel, k) for k in KERNELS if hasattr(kernel, k)}
        run_image = pm_module.CpuPatchMatch.run_image
        clock = self

        def timed(name, fn):
            def call(*args, **kw):
                key = clock.stack[-1] if clock.stack else ("?", "?")
                label = name
                if name == "evaluate_all" and clock.times[key + ("sweep",)][2] > 0:
                    label = "filter"  # older code scored every source again to filter
                elif name in ("consistent", "triangulation_ok", "geometric_errors"):
                    label = "filter"
                t, c = time.perf_counter(), time.process_time()
                out = fn(*args, **kw)
                clock.times[key + (label,)] += (time.perf_counter() - t, time.process_time() - c, 1)
                if name == "sweep" and out is not None:
                    clock.work[key] += np.asarray(out, dtype=np.int64)
                return out
            return call

        def run(self_, ref_name, geometric, raw=False):
            key = (ref_name, "coarse" if raw else "geometric" if geometric else "photometric")
            clock.stack.append(key)
            t, c = time.perf_counter(), time.process_time()
            try:
                return run_image(self_, ref_name, geometric, raw)
            finally:
                clock.times[key + ("total",)] += (time.perf_counter() - t, time.process_time() - c, 1)
                clock.stack.pop()

        for k, fn in saved.items():
            setattr(kernel, k, timed(k, fn))
        pm_module.CpuPatchMatch.run_image = run
        try:
            yield self
        finally:
            for k, fn in saved.items():
                setattr(kernel, k, fn)
            pm_module.CpuPatchMatch.run_image = run_image

    def image(self, name: str, what: str = "total") -> np.ndarray:
        """(wall, cpu) of an image's photometric (its coarse level runs inside) and geometric passes."""
        if what == "total":
            return sum((self.times[(name, p, what)][:2] for p in ("photometric", "geometric")), np.zeros(2))
        return sum((self.times[(name, p, what)][:2] for p in ("coarse", "photometric", "geometric")), np.zeros(2))

    def kernels(self, name: str) -> dict[str, np.ndarray]:
        out = defaultdict(lambda: np.zeros(3))
        for (img, p, k), v in self.times.items():
            if img == name and k != "total":
                out[f"{p} {k}"] += v
        return dict(out)


def measure(sizes: list[int], dark_too: bool = False) -> dict:
    """Timings, work and accuracy of the code in TREE, as printed lines and a summary."""
    import numba

    print(f"numba threads: {numba.get_num_threads()}; code from {TREE}")
    gt_mesh = ensure_ground_truth(SAMPLE) / "ground_truth" / "frame_000" / "mesh.ply"
    summary = {}
    with tempfile.TemporaryDirectory() as tmp:
        ws = Path(tmp) / "ws"
        import_rig(SAMPLE, ws)
        # compile the kernels outside the timings (full size too: the coarse level starts there)
        patch_match(ws, PatchMatchOptions(max_image_size=320, coarse_min_size=300, num_iterations=2,
                                          coarse_iterations=1), force=True, images=[PROFILED])
        for size in sizes:
            options = replace(PatchMatchOptions(), max_image_size=size_or_none(size))
            clock = Clock()
            t0, c0 = time.perf_counter(), time.process_time()
            with clock.running():
                timings = patch_match(ws, options, force=True)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            settings = {k: val for k, val in asdict(options).items() if k in (
                "window_radius", "window_step", "num_iterations", "coarse_iterations", "geom_iterations",
                "max_image_size", "filter_min_num_consistent", "min_texture_snr")}
            label = "full resolution" if size < 0 else f"max_image_size {size}"
            print(f"\n== {label}: {settings}")
            scores = score_workspace_depth_maps(ws, gt_mesh, max_image_size=options.max_image_size)
            rows = []
            for t in timings:
                s, depth, _ = scores[t.name]
                w_, c_ = clock.image(t.name)
                rows.append((w_, c_, s))
                print(f"  {Path(t.name).stem:<16} {depth.shape[1]}x{depth.shape[0]}  wall {w_:5.2f} s, CPU {c_:5.2f} s "
                      f"(photometric {t.photometric_s:5.2f} s, geometric {t.geometric_s:5.2f} s wall) | median "
                      f"{s.median_abs_mm:.4f} mm, valid within 1 mm {s.valid_within_pct:5.1f} %, > 2 mm "
                      f"{s.outliers_pct:4.2f} %")
            mean = {k: float(np.mean([getattr(r[2], k) for r in rows])) for k in
                    ("median_abs_mm", "valid_within_pct", "outliers_pct")}
            per_wall, per_cpu = np.mean([r[0] for r in rows]), np.mean([r[1] for r in rows])
            print(f"  mean per image: wall {per_wall:.2f} s, CPU {per_cpu:.2f} s (CPU / 2 cores = {per_cpu / 2:.2f} s, "
                  f"the wall time of an idle machine); run wall {wall:.1f} s, CPU {cpu:.1f} s for {len(rows)} images; "
                  f"{load()}")
            print(f"  accuracy: median {mean['median_abs_mm']:.4f} mm, valid {mean['valid_within_pct']:.1f} %, "
                  f"outliers {mean['outliers_pct']:.2f} %")
            summary[label] = {"wall_s": per_wall, "cpu_s": per_cpu, **mean}
            if size == sizes[0]:
                profile(clock, ws, options)
                if dark_too:
                    dark(ws, options, gt_mesh, scores[PROFILED][0])
    return summary


def dark(ws: Path, options: PatchMatchOptions, gt_mesh: Path, bright) -> None:
    """Issue 13.5: the profiled image and its sources at the exposure that makes the subject's mean
    grey 15, same sensor noise (tests/fixtures/exposure.py), against the bright maps just made."""
    import shutil

    from colmap_bridge.evaluate.workspace_depth import workspace_ground_truth
    from colmap_bridge.workspace import DenseWorkspace

    sys.path.insert(0, str(REPO))
    from tests.fixtures.exposure import darken_workspace, subject_mean_grey

    dark_ws = ws.parent / "dark"
    shutil.copytree(ws, dark_ws, ignore=shutil.ignore_patterns("*.photometric.bin", "*.geometric.bin"))
    names = [PROFILED] + CpuPatchMatch(dark_ws, options).config[PROFILED]
    truth = workspace_ground_truth(dark_ws, gt_mesh)
    subject = {n: truth[n][1] > 0 for n in names}
    before = subject_mean_grey(DenseWorkspace(dark_ws), names, subject)
    noise_dn = json.loads((SAMPLE / "sample.json").read_text())["noise_dn"]
    darken_workspace(dark_ws, names, 15.0 / before, noise_dn)
    after = subject_mean_grey(DenseWorkspace(dark_ws), names, subject)
    t, c = time.perf_counter(), time.process_time()
    patch_match(dark_ws, options, images=[PROFILED])
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    rows = {}
    for label, w_ in (("bright", ws), ("dark", dark_ws)):
        s, depth, gt = score_workspace_depth_maps(w_, gt_mesh, max_image_size=options.max_image_size, names=[PROFILED])[PROFILED]
        rows[label] = (s, float(((depth > 0) & (gt > 0)).sum() / max((gt > 0).sum(), 1)))
    print(f"\n  dark variant of {Path(PROFILED).stem} (subject mean grey {before:.0f} -> {after:.1f}, noise {noise_dn} grey "
          f"levels; {len(names) - 1} sources darkened too; matched in {wall:.1f} s wall, {cpu:.1f} s CPU; {load()})")
    for label, (s, cov) in rows.items():
        print(f"    {label:<6} coverage {cov:6.1%} of the ground truth another camera sees | median {s.median_abs_mm:.4f} mm, "
              f"valid within 1 mm {s.valid_within_pct:5.1f} %, > 2 mm {s.outliers_pct:4.2f} %")
    print(f"    dark / bright coverage {rows['dark'][1] / rows['bright'][1]:.1%} (issue 13.5 asks >= 90 %)")


def profile(clock: Clock, ws: Path, options: PatchMatchOptions) -> None:
    pm = CpuPatchMatch(ws, options)
    name = PROFILED
    n_src = len(pm.config[name])
    h, w = pm.view(name).image.shape
    active = int(pm._setup(name)[3].sum())  # (the same tuple position in older code)
    print(f"\n  profile of {Path(name).stem} ({w}x{h}, {active} pixels textured enough to match, {n_src} sources): "
          f"CPU s / wall s per kernel")
    per_source = 0.0
    for k, (wall, cpu, calls) in sorted(clock.kernels(name).items(), key=lambda kv: -kv[1][1]):
        print(f"    {k:<28} CPU {cpu:6.2f} s  wall {wall:6.2f} s  ({int(calls)} calls)")
        if k.split()[-1] in ("sweep", "evaluate_all", "polish", "filter"):
            per_source += cpu
    wall, cpu = clock.image(name)
    print(f"    {'image total':<28} CPU {cpu:6.2f} s  wall {wall:6.2f} s; {load()}")
    work = sum((clock.work[(name, p)] for p in ("coarse", "photometric", "geometric")), np.zeros(4, dtype=np.int64))
    if not work.any():
        print("    (this code reports no sweep work: no split or roofline)")
        return
    n_prop, n_ref, ncc_prop, ncc_ref = (int(x) for x in work)
    sweep_cpu = sum(v[1] for k, v in clock.kernels(name).items() if k.endswith("sweep"))
    share = ncc_prop / max(ncc_prop + ncc_ref, 1)
    print(f"    sweep split by source evaluations: propagation {share * sweep_cpu:.2f} s CPU ({n_prop / 1e6:.1f} M planes, "
          f"{ncc_prop / 1e6:.1f} M NCC), refinement {(1 - share) * sweep_cpu:.2f} s ({n_ref / 1e6:.1f} M planes, "
          f"{ncc_ref / 1e6:.1f} M NCC)")
    print(f"    cost per source view: {per_source / n_src:.2f} s CPU of the {cpu:.2f} s (kernels that loop over sources); "
          f"a ring image with 4 sources at this size and texture: about {cpu - per_source + 4 * per_source / n_src:.2f} s CPU")
    roofline(options, h, w, active, n_src, ncc_prop + ncc_ref, cpu)


def roofline(options: PatchMatchOptions, h: int, w: int, active: int, n_src: int, ncc_sweep: int, cpu: float) -> None:
    """The work one image needs at these settings against two cores' arithmetic and memory bandwidth."""
    k = ((2 * options.window_radius) // options.window_step + 1) ** 2
    dense = (2 * options.polish_radius + 1) ** 2
    # NCCs outside the sweeps: the initial costs (every source, each pass and the coarse level),
    # the filter (at most every source) and the polish (3 depths; dense window)
    coarse_active = active / 4 if options.coarse_iterations else 0
    ncc_other = (2 * active + coarse_active) * n_src + 2 * active * n_src
    samples = (ncc_sweep + ncc_other) * k + 3 * active * n_src * dense
    flop = samples * FLOP_PER_SAMPLE + (ncc_sweep + ncc_other + 3 * active * n_src) * FLOP_PER_NCC
    half_sweeps = 2 * (options.num_iterations - options.coarse_iterations + options.geom_iterations
                       + options.coarse_iterations / 4)
    # per half-sweep the state (depth, normal, cost, per-source costs: float64) is read and written
    # whole (red and black pixels share cache lines), the NCC coefficients of the active pixels read,
    # the sources streamed once (the windows of neighbouring pixels overlap in cache)
    state = h * w * (8 + 24 + 8 + 8 * n_src) * 2 + h * w
    traffic = half_sweeps * (state + active * 8 * k + h * w * 4 * n_src)
    mhz = _cpu_mhz()
    bandwidth = _bandwidth()
    scalar = 2 * mhz * 1e6 * FLOP_PER_CYCLE_SCALAR
    vector = 2 * mhz * 1e6 * FLOP_PER_CYCLE_AVX2
    print(f"    roofline: {samples / 1e9:.2f} G window samples, {flop / 1e9:.1f} GFLOP and {traffic / 1e9:.2f} GB of memory "
          f"traffic per image; two cores at {mhz:.0f} MHz: {scalar / 1e9:.1f} GFLOP/s scalar, {vector / 1e9:.0f} GFLOP/s "
          f"AVX2 peak, {bandwidth / 1e9:.1f} GB/s copy bandwidth (measured now, {load()})")
    print(f"    -> bounds per image: {flop / scalar:.2f} s at the scalar peak, {flop / vector:.2f} s at the AVX2 peak, "
          f"{traffic / bandwidth:.2f} s for the traffic; measured {cpu / 2:.2f} s (CPU / 2): {flop / scalar / (cpu / 2):.0%} "
          f"of the scalar peak, compute-bound (arithmetic intensity {flop / traffic:.0f} FLOP/B); the bilinear "
          f"samples are 4 scattered loads each, which keeps the window loop scalar")


def _cpu_mhz() -> float:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("cpu MHz"):
                return float(line.split(":")[1])
    except OSError:
        pass
    return 2500.0


def _bandwidth() -> float:
    """Bytes per second a large copy moves (read + write) on this machine, now."""
    a = np.ones(32 * 1024 * 1024)  # 256 MB
    b = np.empty_like(a)
    best = 0.0
    for _ in range(3):
        t = time.perf_counter()
        np.copyto(b, a)
        best = max(best, 2 * a.nbytes / (time.perf_counter() - t))
    return best


def middlebury() -> None:
    """Generality: neighbouring depth maps of Middlebury's dino ring agree (no ground truth there)."""
    from colmap_bridge.evaluate.agreement import neighbour_agreement

    data = TREE / "tests" / "data" / "middlebury" / "dinoSparseRing"
    if not data.is_dir():
        data = TREE.parent / "shared" / "data" / "middlebury" / "dinoSparseRing"
    names = ["dinoSR0004.png", "dinoSR0005.png", "dinoSR0006.png"]
    with tempfile.TemporaryDirectory() as tmp:
        ws = Path(tmp) / "ws"
        import_rig(data, ws)
        options = PatchMatchOptions(depth_min=500.0, depth_max=900.0)
        t0 = time.perf_counter()
        patch_match(ws, options, images=names)
        print(f"\n== Middlebury dinoSparseRing (640x480, real, weak texture), {time.perf_counter() - t0:.1f} s; {load()}")
        pm = CpuPatchMatch(ws, options)
        for name in names:
            view = pm.view(name)
            d = pm.ws.read_map(name, "geometric")
            other = pm.view(pm.config[name][0])
            share, landed = neighbour_agreement(d, view.K, view.R, view.t,
                                                pm.ws.read_map(other.name, "photometric"), other.K, other.R, other.t)
            print(f"  {name}: {int((d > 0).sum())} depths; {share:.1%} of the {landed} that land on {other.name}'s map "
                  f"agree within 1 % depth")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="-1,640", help="max_image_size values (-1: full resolution); the first is profiled")
    ap.add_argument("--baseline", type=Path, help="a checkout of older code to measure in the same run")
    ap.add_argument("--no-middlebury", action="store_true")
    ap.add_argument("--dark", action="store_true", help="also match a dark variant of the profiled image (issue 13.5)")
    ap.add_argument("--summary", type=Path, help=argparse.SUPPRESS)  # the baseline's child writes its summary here
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    ours = measure(sizes, dark_too=args.dark and not args.summary)
    if args.summary:
        args.summary.write_text(json.dumps(ours))
        return
    if args.baseline:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "summary.json"
            print(f"\n######## baseline: the same measurement with the code in {args.baseline}")
            env = dict(os.environ, BENCH_PATCHMATCH_TREE=str(args.baseline.resolve()))
            subprocess.run([sys.executable, __file__, "--sizes", args.sizes, "--summary", str(out)], env=env, check=True)
            base = json.loads(out.read_text())
        print("\n== this code against the baseline (same run; CPU time is what the load inflates least)")
        for label, o in ours.items():
            b = base.get(label)
            if b:
                print(f"  {label}: CPU per image {o['cpu_s']:.2f} s vs {b['cpu_s']:.2f} s ({o['cpu_s'] / b['cpu_s']:.2f}x), "
                      f"wall {o['wall_s']:.2f} vs {b['wall_s']:.2f} s; median {o['median_abs_mm']:.4f} vs "
                      f"{b['median_abs_mm']:.4f} mm, valid {o['valid_within_pct']:.1f} vs {b['valid_within_pct']:.1f} %, "
                      f"outliers {o['outliers_pct']:.2f} vs {b['outliers_pct']:.2f} %")
        print(f"  {load()}")
    if not args.no_middlebury:
        middlebury()


if __name__ == "__main__":
    main()
