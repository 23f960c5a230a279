"""Data placement: every worker reads the capture and writes OUT through the same paths (a shared
filesystem). Checked before any frame is sent, so a worker on a machine without the mount is an error
naming that worker and path, not a pile of failed frames.

Each worker lists the calibration files the driver saw and writes a probe file into OUT (and the
deliverable folder); the driver must then see every probe, which a folder that only exists locally on
the worker (same path, different disk) would not give it.
"""
from __future__ import annotations

import os
import socket
import uuid
from pathlib import Path

from ..errors import BridgeError

PROBE_PREFIX = ".colmap-bridge-probe-"


def probe_paths(capture: str, expected: list[str], writable: dict[str, str], token: str) -> dict:
    """Runs on a worker: what of the capture it can read, and probe files in each writable folder."""
    problems: list[tuple[str, str, str]] = []
    if not os.path.isdir(capture):
        problems.append(("capture", capture, "does not exist or is not a folder"))
    else:
        for path in expected:
            if not os.access(path, os.R_OK):
                problems.append(("capture", path, "cannot be read"))
                break
    probes: dict[str, str] = {}
    for what, folder in writable.items():
        probe = os.path.join(folder, f"{PROBE_PREFIX}{token}-{uuid.uuid4().hex[:8]}")
        try:
            with open(probe, "w") as f:
                f.write(socket.gethostname())
            probes[what] = probe
        except OSError as e:
            problems.append((what, folder, f"cannot be written ({e.strerror or e})"))
    return {"host": socket.gethostname(), "pid": os.getpid(), "problems": problems, "probes": probes}


def check_workers(client, capture: Path, expected: list[Path], writable: dict[str, Path]) -> int:
    """Raise a BridgeError naming the first worker that cannot see a path; returns the worker count."""
    token = uuid.uuid4().hex[:8]
    answers = client.run(probe_paths, str(capture), [str(p) for p in expected],
                         {k: str(v) for k, v in writable.items()}, token)
    try:
        for address, answer in sorted(answers.items()):
            who = f"worker {address} (host {answer['host']})"
            for what, path, problem in answer["problems"]:
                raise BridgeError(f"{who} cannot use the {_NAMES[what]} {path}: {problem}; every worker must see "
                                  "the capture and OUT at the same paths (a shared filesystem)", file=path,
                                  field=f"worker {address}")
            for what, probe in answer["probes"].items():
                if not os.path.exists(probe):
                    raise BridgeError(f"{who} wrote {probe}, which this machine does not see: the {_NAMES[what]} "
                                      "is not the same folder there (a shared filesystem is needed)",
                                      file=writable[what], field=f"worker {address}")
    finally:
        probes = [probe for answer in answers.values() for probe in answer["probes"].values()]
        client.run(remove_files, probes, on_error="ignore")  # also those on a worker's own disk
        for probe in probes:
            Path(probe).unlink(missing_ok=True)
    return len(answers)


def remove_files(paths: list[str]) -> None:
    for path in paths:
        try:
            os.unlink(path)
        except OSError:
            pass


_NAMES = {"capture": "capture folder", "out": "output folder", "deliver": "deliverable folder"}
