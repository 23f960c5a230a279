"""What a worker runs for one frame. A task's payload is paths, a frame key and the options (a few kB):
images, clouds and meshes go through the shared filesystem, never through the scheduler.

A frame is the pipeline's own per-frame function, so its files are those ``reconstruct`` writes, and
its stage records decide what a retry or a rerun still has to do: a frame whose worker died resumes
elsewhere after its last finished stage.
"""
from __future__ import annotations

import os
import shutil
import socket
import traceback
from dataclasses import dataclass
from pathlib import Path

from ..pipeline.frame import frame_folder
from ..pipeline.options import ReconstructOptions
from .usage import Meter, tree_bytes

LOG = "reconstruct.log"


@dataclass(frozen=True)
class FrameJob:
    capture: str
    out: str
    key: str
    options: ReconstructOptions
    threads: int | None  # None: leave the worker's thread pools as they were started
    run: str  # this batch run's token (event topic, log lines)
    inputs: tuple[str, ...] = ()  # the frame's images and the calibration, for the bytes-in figure


def worker_identity() -> tuple[str, object | None]:
    """(address, the Worker) inside a Dask worker, ("local", None) elsewhere (tests, a plain call)."""
    try:
        from distributed import get_worker

        worker = get_worker()
        return worker.address, worker
    except (ImportError, ValueError):
        return "local", None


def emit(dask_worker, run: str, **message) -> None:
    """A progress event for the driver (the scheduler forwards it to the topic's subscribers)."""
    if dask_worker is not None:
        dask_worker.log_event(topic(run), message)


def topic(run: str) -> str:
    return f"colmap-bridge-{run}"


def frame_log(out: Path, key: str, name: str = LOG):
    from ..pipeline.run import FrameLog

    return FrameLog(Path(out) / frame_folder(key) / "logs" / name)


def remove_stale_temporaries(folder: Path) -> list[Path]:
    """``.tmp-*`` / ``.old-*`` left by a process killed in the middle of an atomic write: never mistaken
    for results, but not worth keeping. Only one attempt of a frame runs at a time, so none is live."""
    removed = []
    if not folder.is_dir():
        return removed
    for root, dirs, files in os.walk(folder):
        for name in [d for d in dirs if d.startswith((".tmp-", ".old-"))]:
            shutil.rmtree(Path(root) / name, ignore_errors=True)
            dirs.remove(name)
            removed.append(Path(root) / name)
        for name in files:
            if name.startswith((".tmp-", ".old-")):
                (Path(root) / name).unlink(missing_ok=True)
                removed.append(Path(root) / name)
    return removed


def reconstruct_task(job: FrameJob) -> dict:
    """Run one frame (stages that are already done are skipped) and return its manifest entry."""
    from ..pipeline.run import manifest_entry, reconstruct_frame

    address, worker = worker_identity()
    out = Path(job.out)
    log = frame_log(out, job.key)
    log(f"batch {job.run}: attempt on worker {address} (host {socket.gethostname()}, pid {os.getpid()})")
    try:
        for stale in remove_stale_temporaries(out / frame_folder(job.key)):
            log(f"batch {job.run}: removed {stale.name}, left by an interrupted attempt")
        if job.threads is not None and worker is not None:
            from .workers import set_threads

            set_threads(job.threads)
        emit(worker, job.run, frame=job.key, state="running", worker=address)
        with Meter() as meter:
            result = reconstruct_frame(job.capture, out, job.key, job.options)
    except BaseException as e:
        log(f"batch {job.run}: failed on worker {address}: {type(e).__name__}: {e}\n{traceback.format_exc()}")
        emit(worker, job.run, frame=job.key, state="error", worker=address)
        raise
    stages = result.timings["stages"]
    entry = manifest_entry(result, out)
    entry.update({
        "timings": {"stages_s": {n: t["seconds"] for n, t in stages.items()}, "total_s": result.timings["total_s"]},
        "ran": [n for n, t in stages.items() if t["ran"]],
        "worker": address, "host": socket.gethostname(),
        "usage": meter.to_dict() | {"bytes_in": tree_bytes(*map(Path, job.inputs)),
                                    "bytes_out": tree_bytes(result.folder)},
    })
    emit(worker, job.run, frame=job.key, state="reconstructed", worker=address)
    return entry
