"""The task after a frame's reconstruction: the Blender add-on's headless ``process`` (clean, fill holes,
bake, export) into DELIVER/frame_<key>/, run as a child process so that Blender's state never lives in
a worker and a crash in Blender takes only that child down.

The child reads a one-frame output folder: OUT/frame_<key>/manifest.json (the same format as
OUT/manifest.json, for this frame alone), written here because OUT/manifest.json is only written by the
driver, once. A ``deliver`` stage record beside the frame's others makes a rerun skip finished
deliverables.
"""
from __future__ import annotations

import importlib.util
import os
import shlex
import socket
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path

from ..errors import BridgeError
from ..pipeline.frame import frame_folder
from ..pipeline.options import ReconstructOptions
from .tasks import emit, frame_log, worker_identity
from .usage import tree_bytes

STAGE = "deliver"
LOG = "deliver.log"


class DeliverError(BridgeError):
    """The add-on's process failed for a frame."""


@dataclass(frozen=True)
class DeliverJob:
    capture: str
    out: str
    key: str
    target: str  # DELIVER/frame_<key>
    options: ReconstructOptions  # the reader and matchers, for the one-frame manifest
    command: str  # template with {python}, {frame_dir}, {target}, {frame}
    args: tuple[str, ...]
    run: str
    force: bool = False  # redo it even if up to date


def deliver_command(job: DeliverJob) -> list[str]:
    folder = Path(job.out) / frame_folder(job.key)
    fields = {"python": sys.executable, "frame_dir": str(folder), "target": job.target, "frame": job.key}
    return [part.format(**fields) for part in shlex.split(job.command)] + list(job.args)


def _child_environment() -> dict[str, str]:
    """The add-on sits beside the bridge in a checkout; make ``-m blender_addon`` find it from any cwd."""
    env = dict(os.environ)
    root = Path(__file__).resolve().parents[2]
    if importlib.util.find_spec("blender_addon") is None and (root / "blender_addon" / "__main__.py").is_file():
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(root), env.get("PYTHONPATH")]))
    return env


def write_frame_manifest(job: DeliverJob, entry: dict) -> Path:
    """OUT/frame_<key>/manifest.json: this frame alone, paths relative to its own folder."""
    from ..pipeline.run import prepare, write_manifest

    cap, options, matchers = prepare(job.capture, replace(job.options, frames=(job.key,)))
    prefix = frame_folder(job.key) + "/"
    local = {k: (v[len(prefix):] if isinstance(v, str) and v.startswith(prefix) else v) for k, v in entry.items()
             if k in ("name", "workspace", "fused", "mesh", "report", "quality")}
    folder = Path(job.out) / frame_folder(job.key)
    return write_manifest(folder, cap, [local], matchers)


def deliver_task(entry: dict, job: DeliverJob) -> dict:
    """Run the add-on's process for one reconstructed frame (unless its deliverable is up to date)."""
    from ..pipeline.stages import StageRunner

    address, worker = worker_identity()
    folder = Path(job.out) / frame_folder(job.key)
    log = frame_log(Path(job.out), job.key)
    emit(worker, job.run, frame=job.key, state="delivering", worker=address)
    write_frame_manifest(job, entry)
    command = deliver_command(job)
    runner = StageRunner(folder, force=job.force, log=lambda m: log(f"frame {job.key}: {m}"))
    ws = folder / "workspace"
    usage: dict = {}
    try:
        result = runner.run(STAGE, lambda resume: _run_child(command, folder / "logs" / LOG, usage),
                            inputs=[folder / "mesh.ply", ws / "images", ws / "sparse"],
                            params={"command": job.command, "args": list(job.args), "target": job.target},
                            outputs=[Path(job.target)])
    except BaseException as e:
        log(f"batch {job.run}: deliver failed on worker {address}: {type(e).__name__}: {e}")
        raise
    emit(worker, job.run, frame=job.key, state="delivered", worker=address)
    return entry | {"deliverable": job.target, "delivered": result.ran,
                    "deliver_usage": usage | {"seconds": round(result.seconds, 3), "host": socket.gethostname(),
                                              "worker": address, "bytes_out": tree_bytes(Path(job.target))}}


def _run_child(command: list[str], log_path: Path, usage: dict) -> dict:
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "a", encoding="utf-8") as out:
        out.write(f"$ {shlex.join(command)}\n")
        out.flush()
        try:
            child = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=_child_environment())
        except OSError as e:
            raise DeliverError(f"cannot start the deliver command ({e.strerror or e})", file=command[0],
                               field="deliver_command") from None
        try:
            _, status, rusage = os.wait4(child.pid, 0)  # wait4: the child's own peak memory
        except BaseException:
            child.kill()
            child.wait()
            raise
        child.returncode = os.waitstatus_to_exitcode(status)
    usage["peak_rss_mb"] = round(rusage.ru_maxrss / 1024.0, 1)
    usage["cpu_s"] = round(rusage.ru_utime + rusage.ru_stime, 3)
    if child.returncode != 0:
        tail = [ln for ln in log_path.read_text(encoding="utf-8", errors="replace").splitlines() if ln.strip()]
        last = tail[-1] if tail else "(no output)"
        raise DeliverError(f"the add-on's process exited with code {child.returncode}: {last} (log: {log_path})",
                           file=log_path, field="deliver")
    return {"command": command, "peak_rss_mb": usage["peak_rss_mb"]}
