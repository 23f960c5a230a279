"""``batch``: the frames of a capture as Dask tasks, then OUT/manifest.json written once, here.

One task per frame runs the frame's stage chain (import -> matchers -> fusion -> cleanup -> mesh ->
report) through the pipeline's per-frame function; with a deliverable folder, the add-on's ``process``
for that frame follows as a second task. Workers never write OUT/manifest.json: they return each
frame's entry, and the driver writes the manifest when the run ends (also when it is interrupted).
"""
from __future__ import annotations

import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..cancel import CancelToken, Cancelled
from ..errors import BridgeError
from ..pipeline.frame import frame_folder
from ..pipeline.options import ReconstructOptions
from ..contract import manifest
from ..mvs.registry import parse_matchers
from ..pipeline.preflight import check_before_work
from ..pipeline.run import ground_truth_for, write_manifest
from ..progress import Progress
from ..rig.capture import CaptureOptions, load_capture
from .deliver import DeliverJob, deliver_task
from .options import BatchOptions, select_frames
from .placement import check_workers
from .progress import FrameProgress
from .tasks import LOG, FrameJob, reconstruct_task, topic
from .workers import connect, plan_local

POLL_S = 0.2


@dataclass
class BatchSummary:
    out: Path
    manifest: Path
    frames: list[dict] = field(default_factory=list)  # manifest entries of the frames that finished, in order
    failed: list[dict] = field(default_factory=list)  # failure records (also in the manifest's "failed")
    wall_s: float = 0.0
    scheduler: str = ""
    dashboard: str | None = None
    workers: int = 0
    threads_per_worker: int | None = None
    cancelled: bool = False

    @property
    def ok(self) -> bool:
        return not self.failed and not self.cancelled

    @property
    def skipped(self) -> list[str]:
        """Frames whose every stage (and deliverable) was already up to date."""
        return [e["name"] for e in self.frames if not e.get("ran") and not e.get("delivered")]


def batch(capture: str | Path, out: str | Path, options: ReconstructOptions = ReconstructOptions(),
          batch_options: BatchOptions | None = None, *, progress: Progress | None = None,
          cancel: CancelToken | None = None,
          on_frame: Callable[[dict], None] | None = None, on_start: Callable[[str], None] | None = None,
          **settings) -> BatchSummary:
    """Reconstruct the frames of ``capture`` into ``out`` on a Dask cluster; returns a BatchSummary.

    ``settings`` are BatchOptions fields (frames, scheduler, workers, threads_per_worker, retries,
    deliver, deliver_command, deliver_args, force_deliver). ``progress`` gets the "batch" task's updates
    over frames (done, failed, running). Without a scheduler a LocalCluster sized to this machine
    is started and closed. A frame that keeps failing is recorded, with its error and log, under
    "failed" in OUT/manifest.json while the other frames finish. Bad input raises a BridgeError.
    """
    bopts = replace(batch_options or BatchOptions(), **settings).validate()
    options = options.validate()
    cancel = cancel or CancelToken()
    capture, out = Path(capture).absolute(), Path(out).absolute()
    deliver = Path(bopts.deliver).absolute() if bopts.deliver is not None else None
    matchers = parse_matchers(options.matchers)
    cap = load_capture(capture, CaptureOptions(reader=options.reader, missing=options.missing))
    keys = select_frames(bopts.frames if bopts.frames is not None else options.frames, [f.key for f in cap.frames],
                         root=capture)
    cap.frames = [f for f in cap.frames if f.key in keys]
    # every image and the matchers' needs before a cluster starts; the memory of a LocalCluster's
    # workers at once (a scheduler elsewhere has its own machines, unknown here)
    workers = (plan_local(len(keys), bopts.workers, bopts.threads_per_worker).workers
               if bopts.scheduler is None else None)
    cap.check_notes = check_before_work(cap, options, matchers, workers=workers).notes
    if on_start:
        for note in cap.check_notes:
            on_start(f"note: {note}")
    options = replace(options, frames=None)  # each task takes its own frame
    for key in keys:
        ground_truth_for(options.gt, cap, key)  # a bad --gt is an error before any frame runs
    out.mkdir(parents=True, exist_ok=True)
    writable = {"out": out}
    if deliver is not None:
        if deliver == out or any(p.parent == out and p.name.startswith("frame_") for p in (deliver, *deliver.parents)):
            raise BridgeError("the deliverable folder must not be OUT or one of its frame folders", file=deliver,
                              field="deliver")
        deliver.mkdir(parents=True, exist_ok=True)
        writable["deliver"] = deliver

    summary = BatchSummary(out=out, manifest=out / manifest.FILE)
    t0 = time.perf_counter()
    with connect(scheduler=bopts.scheduler, frames=len(keys), workers=bopts.workers,
                 threads=bopts.threads_per_worker, retries=bopts.retries) as conn:
        summary.scheduler, summary.dashboard = conn.scheduler, conn.dashboard
        summary.threads_per_worker = conn.plan.threads_per_worker if conn.plan else bopts.threads_per_worker
        if on_start:
            on_start(conn.plan.describe() if conn.plan else f"scheduler {conn.scheduler}")
            if conn.dashboard:
                on_start(f"dashboard: {conn.dashboard}")
        summary.workers = check_workers(conn.client, capture, cap.calibration_files, writable)
        run = uuid.uuid4().hex[:8]
        board = FrameProgress(list(keys), progress)
        try:
            _run_frames(conn.client, cap, out, deliver, keys, options, bopts, summary, board, run,
                        threads=None if conn.plan else bopts.threads_per_worker, cancel=cancel, on_frame=on_frame)
        finally:
            summary.wall_s = time.perf_counter() - t0
            order = {k: i for i, k in enumerate(keys)}
            summary.frames.sort(key=lambda e: order[e["name"]])
            summary.failed.sort(key=lambda e: order[e["name"]])
            write_manifest(out, cap, summary.frames, matchers, failures=summary.failed)
    if summary.cancelled:
        raise Cancelled("cancelled")
    return summary


def _run_frames(client, cap, out: Path, deliver: Path | None, keys, options: ReconstructOptions, bopts: BatchOptions,
                summary: BatchSummary, board: FrameProgress, run: str, *, threads: int | None, cancel: CancelToken,
                on_frame) -> None:
    from distributed import as_completed

    client.subscribe_topic(topic(run), lambda event: board.event(event[1]))
    futures, reconstructions = {}, {}
    for key in keys:
        frame = cap.frame(key)
        inputs = tuple(str(p) for p in [*frame.images.values(), *cap.calibration_files])
        job = FrameJob(str(cap.root), str(out), key, options, threads, run, inputs)
        recon = client.submit(reconstruct_task, job, key=f"colmap-bridge-{run}-frame-{key}", retries=bopts.retries,
                              pure=False)
        futures[recon], reconstructions[key] = (key, "reconstruct"), recon
        if deliver is not None:
            djob = DeliverJob(str(cap.root), str(out), key, str(deliver / frame_folder(key)), options,
                              bopts.deliver_command, tuple(bopts.deliver_args), run,
                              force=bopts.force_deliver or options.force is True)
            # priority: a finished frame's deliverable goes before the next frame starts
            done = client.submit(deliver_task, recon, djob, key=f"colmap-bridge-{run}-deliver-{key}",
                                 retries=bopts.retries, pure=False, priority=1)
            futures[done] = (key, "deliver")
    pending = as_completed(list(futures))
    failed_keys: set[str] = set()
    try:
        while True:
            if cancel.cancelled:
                summary.cancelled = True
                client.cancel(list(futures), force=True)
                return
            if pending.is_empty():
                return
            if not pending.has_ready():
                time.sleep(POLL_S)
                continue
            for future in pending.next_batch(block=False):
                if cancel.cancelled:
                    break  # the rest are cancelled at the top of the loop, not recorded as done
                key, step = futures[future]
                if future.status == "finished":
                    entry = future.result()
                    if step == "deliver" or deliver is None:
                        summary.frames = [e for e in summary.frames if e["name"] != key] + [entry]
                        board.finish(key, failed=False)
                        if on_frame:
                            on_frame(entry)
                    elif step == "reconstruct":
                        summary.frames.append(entry)  # reconstructed; replaced when its deliverable is done
                elif future.status == "error" and key not in failed_keys:
                    failed_keys.add(key)
                    if reconstructions[key].status == "error":
                        step, future = "reconstruct", reconstructions[key]  # a deliver task fails with it
                    if step == "reconstruct":
                        summary.frames = [e for e in summary.frames if e["name"] != key]
                    summary.failed.append(_failure(out, key, step, future, run, bopts.retries))
                    board.finish(key, failed=True)
                    if on_frame:
                        on_frame(summary.failed[-1])
    except KeyboardInterrupt:
        summary.cancelled = True
        client.cancel(list(futures), force=True)
    finally:
        client.unsubscribe_topic(topic(run))


def _failure(out: Path, key: str, step: str, future, run: str, retries: int) -> dict:
    """The manifest's record of a frame that failed: its error, log and attempts."""
    error = future.exception()
    log = out / frame_folder(key) / "logs" / LOG
    attempts = None
    if log.is_file():
        marker = f"batch {run}: {'attempt on worker' if step == 'reconstruct' else 'deliver failed'}"
        attempts = sum(marker in line for line in log.read_text(encoding="utf-8", errors="replace").splitlines())
    message = " ".join(str(error).split()) or type(error).__name__
    return {"name": key, "status": "failed", "stage": step, "error": f"{type(error).__name__}: {message}",
            "log": log.relative_to(out).as_posix() if log.is_file() else None, "attempts": attempts,
            "retries": retries}
