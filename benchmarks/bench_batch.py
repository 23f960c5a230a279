"""``batch`` on a LocalCluster: frames per hour for 1 and 2 workers, a worker's memory high-water mark per
frame, the scheduler's overhead per frame, bytes in and out per frame.

    .venv/bin/python benchmarks/bench_batch.py [--frames 4] [--workers 1,2] [--max-image-size -1]
                                               [--matchers patchmatch,seedgrow] [--deliver [--deliver-args ARGS]]

The sequence: the sample frame (samples/face_rig, 1280x1024, six cameras) copied to --frames frames,
one folder each (copies, not links, so no frame reads another's pages from the cache); every frame
costs what the sample frame costs. (`python -m samples.generator OUT --frames N` renders a moving
subject instead, with Cycles: slow; pass it with --capture.) numba's kernels are compiled and cached by
a small warm-up run first, as in every run after the first.

For each worker count W the LocalCluster gets W workers x (cores // W) threads, and a fresh OUT:
  frames/hour      frames / (wall - cluster start), and with the start counted
  per frame        wall and CPU seconds on the worker, peak RSS of the worker during that frame
                   (reset per frame through /proc/self/clear_refs), bytes of images in and files out,
                   bytes through the worker's read/write calls (page cache included: stage records hash
                   their inputs, so a frame re-reads what it wrote)
  overhead         worker time outside frames per frame ((W x frame wall - sum of frame walls) / frames:
                   dispatch, results, and any idle tail), the mean gap between one frame's end and the
                   next frame's start on the same worker, and 200 empty tasks with a frame's payload
Load averages and the driver's CPU time are printed beside every timing: the machine is shared.
"""
from __future__ import annotations

import argparse
import os
import pickle
import shlex
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from colmap_bridge.cluster import batch  # noqa: E402
from colmap_bridge.cluster.tasks import FrameJob  # noqa: E402
from colmap_bridge.cluster.workers import plan_local, usable_cores  # noqa: E402
from colmap_bridge.pipeline import ReconstructOptions, reconstruct  # noqa: E402
from colmap_bridge.validation import size_or_none  # noqa: E402
from colmap_bridge.mvs.registry import parse_matchers  # noqa: E402

SAMPLE = REPO / "samples" / "face_rig"


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def replicate(sample: Path, out: Path, frames: int) -> Path:
    """The sample's first frame as ``frames`` frames: calibration shared, images copied and renamed."""
    src_key = "000"
    shutil.copytree(sample / "calib", out / "calib")
    src = sample / f"frame_{src_key}"
    for i in range(frames):
        key = f"{i:03d}"
        dst = out / f"frame_{key}"
        dst.mkdir(parents=True)
        for image in sorted(src.iterdir()):
            shutil.copyfile(image, dst / image.name.replace(f"_{src_key}.", f"_{key}."))
    return out


def noop(job: FrameJob) -> str:
    return job.key


def run_once(capture: Path, out: Path, options: ReconstructOptions, workers: int, args) -> dict:
    cores = usable_cores()
    plan = plan_local(args.frames, workers=workers, cores=cores)
    started = {}
    cpu0, t0 = time.process_time(), time.perf_counter()
    deliver = {} if not args.deliver else {"deliver": out.parent / f"deliver-{workers}",
                                           "deliver_args": tuple(shlex.split(args.deliver_args))}
    load_before = load()
    summary = batch(capture, out, options, workers=plan.workers, threads_per_worker=plan.threads_per_worker,
                    on_start=lambda line: started.setdefault("t", time.perf_counter()), **deliver)
    wall = time.perf_counter() - t0
    assert summary.ok, summary.failed
    startup = started["t"] - t0
    frames = summary.frames
    walls = [f["usage"]["wall_s"] for f in frames]
    gaps = []
    for worker in {f["worker"] for f in frames}:
        mine = sorted((f for f in frames if f["worker"] == worker), key=lambda f: f["usage"]["started"])
        gaps += [b["usage"]["started"] - a["usage"]["finished"] for a, b in zip(mine, mine[1:])]
    busy = [f["usage"]["wall_s"] + f.get("deliver_usage", {}).get("seconds", 0.0) for f in frames]
    return {"plan": plan, "wall": wall, "startup": startup, "driver_cpu": time.process_time() - cpu0,
            "load_before": load_before, "load_after": load(), "frames": frames, "walls": walls, "gaps": gaps,
            "overhead": (plan.workers * (wall - startup) - sum(busy)) / len(frames), "scheduler": summary.scheduler}


def empty_tasks(capture: Path, out: Path, options: ReconstructOptions, count: int = 200) -> tuple[float, int]:
    """Seconds per empty task with a frame's payload, on a 2-worker LocalCluster; the payload's bytes."""
    from colmap_bridge.cluster.workers import connect

    job = FrameJob(str(capture), str(out), "000", options, None, "bench", tuple(str(p) for p in capture.rglob("*.png")))
    with connect(scheduler=None, frames=2, workers=2, threads=1, retries=0) as conn:
        client = conn.client
        client.gather(client.map(noop, [job] * 4, pure=False))  # connections and imports warm
        t0 = time.perf_counter()
        futures = [client.submit(noop, job, pure=False) for _ in range(count)]
        client.gather(futures)
        return (time.perf_counter() - t0) / count, len(pickle.dumps(job))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--workers", default="1,2", help="worker counts to measure")
    ap.add_argument("--max-image-size", type=int, default=-1)
    ap.add_argument("--matchers", help="default: every installed matcher")
    ap.add_argument("--capture", type=Path, help="a sequence to use instead of the replicated sample frame")
    ap.add_argument("--deliver", action="store_true", help="also the add-on's process per frame (needs bpy)")
    ap.add_argument("--deliver-args", default="", help="arguments for process, e.g. '--resolution 2048'")
    args = ap.parse_args()
    matchers = parse_matchers(args.matchers)
    options = ReconstructOptions(max_image_size=size_or_none(args.max_image_size), matchers=matchers, gt=None)
    size = "full resolution" if options.max_image_size is None else f"max_image_size {options.max_image_size}"
    print(f"cores {usable_cores()}, matchers {', '.join(matchers)}, {size}, load average {load()} "
          "(other jobs share this machine)")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        capture = args.capture or replicate(SAMPLE, tmp / "capture", args.frames)
        args.frames = len([p for p in capture.iterdir() if p.name.startswith("frame_")]) if args.capture else args.frames
        t0 = time.perf_counter()
        reconstruct(SAMPLE, tmp / "warm", ReconstructOptions(max_image_size=200, matchers=matchers, gt=None))
        print(f"warm-up (numba kernels cached): {time.perf_counter() - t0:.1f} s, load average {load()}")
        runs = {}
        for workers in (int(w) for w in args.workers.split(",")):
            r = runs[workers] = run_once(capture, tmp / f"out-{workers}", options, workers, args)
            p, n = r["plan"], len(r["frames"])
            frame_time = r["wall"] - r["startup"]
            print(f"\n== {p.workers} worker(s) x {p.threads_per_worker} thread(s), {n} frames: {r['wall']:.1f} s wall "
                  f"(cluster start {r['startup']:.1f} s), driver CPU {r['driver_cpu']:.1f} s, load average "
                  f"{r['load_before']} -> {r['load_after']}")
            print(f"  frames/hour {3600 * n / frame_time:.1f} ({3600 * n / r['wall']:.1f} with the cluster start)")
            for f in r["frames"]:
                u = f["usage"]
                line = (f"  frame {f['name']} on {f['worker']}: {u['wall_s']:.1f} s wall, {u['cpu_s']:.1f} s CPU, "
                        f"peak RSS {u['peak_rss_mb']:.0f} MB{'' if u['peak_is_per_frame'] else ' (process peak)'}, "
                        f"in {u['bytes_in'] / 1e6:.1f} MB, out {u['bytes_out'] / 1e6:.1f} MB, read/write calls "
                        f"{u['io_bytes'].get('read', 0) / 1e6:.0f}/{u['io_bytes'].get('written', 0) / 1e6:.0f} MB; "
                        + ", ".join(f"{k} {v:.1f}" for k, v in f["timings"]["stages_s"].items()))
                if "deliver_usage" in f:
                    d = f["deliver_usage"]
                    line += (f"; deliver {d['seconds']:.1f} s wall, {d['cpu_s']:.1f} s CPU, "
                             f"child peak {d['peak_rss_mb']:.0f} MB, "
                             f"deliverable {d['bytes_out'] / 1e6:.1f} MB")
                print(line)
            print(f"  overhead per frame: {r['overhead']:.2f} s of worker time outside frames; mean gap between "
                  f"frames on a worker {statistics.mean(r['gaps']) if r['gaps'] else float('nan'):.3f} s")
        per_task, payload = empty_tasks(capture, tmp / "out-1", options)
        print(f"\n== scheduler: {per_task * 1000:.2f} ms per empty task with a frame's payload ({payload} bytes "
              f"pickled), 2 workers, load average {load()}")
        if 1 in runs and 2 in runs:
            print(f"  2 workers / 1 worker, frames per hour: "
                  f"{(runs[1]['wall'] - runs[1]['startup']) / (runs[2]['wall'] - runs[2]['startup']):.2f}x")


if __name__ == "__main__":
    main()
