"""Run the bridge (`colmap-bridge reconstruct ...`) as a child process: progress from its output, cancel.

No bpy here: the modal operator polls a BridgeProcess from a timer, tests drive it with a fake command.
"""
from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import threading
from dataclasses import dataclass
from pathlib import Path

DEFAULT_EXECUTABLE = "colmap-bridge"
DEFAULT_ARGUMENTS = "reconstruct {capture} -o {output}"
# a sequence through Dask: a LocalCluster on this machine, or the scheduler given in the panel
BATCH_ARGUMENTS = "batch {capture} -o {output}"
# batch's exit code when it ran but some frames failed: the others are there to import
SOME_FRAMES_FAILED = 3
_PERCENT = re.compile(r"(\d{1,3}(?:\.\d+)?)%")
_COUNT = re.compile(r"(?<![\d.])(\d+)/(\d+)(?![\d.])")
_KEEP_LINES = 200


def bridge_command(executable: str, arguments: str, capture: str | Path, output: str | Path) -> list[str] | None:
    """The command line to run, or None when no bridge executable is found.

    executable: a program with optional leading arguments ("python /x/fake.py"); empty means
    `colmap-bridge` on PATH. arguments: a template with {capture} and {output}.
    """
    program = shlex.split(executable) if executable.strip() else [DEFAULT_EXECUTABLE]
    found = shutil.which(program[0])
    if found is None:
        return None
    fields = {"capture": str(capture), "output": str(output)}
    return [found, *program[1:], *(part.format(**fields) for part in shlex.split(arguments or DEFAULT_ARGUMENTS))]


def batch_arguments(template: str, scheduler: str = "", workers: int = 0) -> str:
    """The batch arguments with the panel's scheduler address (empty: this machine) and worker count
    (0: from the cores) appended."""
    parts = [template or BATCH_ARGUMENTS]
    if scheduler.strip():
        parts.append(f"--scheduler {shlex.quote(scheduler.strip())}")
    elif workers > 0:
        parts.append(f"--workers {int(workers)}")
    return " ".join(parts)


def parse_progress(line: str) -> float | None:
    """A 0..1 fraction from a progress line: "40%" (tqdm) or "3/10"; None when the line has neither."""
    match = _PERCENT.search(line)
    if match:
        return min(float(match.group(1)) / 100.0, 1.0)
    match = _COUNT.search(line)
    if match and int(match.group(2)) > 0:
        return min(int(match.group(1)) / int(match.group(2)), 1.0)
    return None


@dataclass
class ProcessState:
    running: bool
    returncode: int | None
    fraction: float | None
    last_line: str
    cancelled: bool


class BridgeProcess:
    """One child process; its stdout and stderr are read together on a thread, split at \\n and \\r
    (tqdm redraws its bar with \\r)."""

    def __init__(self, command: list[str], cwd: str | Path | None = None):
        self.command = list(command)
        self.cwd = cwd
        self.lines: list[str] = []
        self.fraction: float | None = None
        self.cancelled = False
        self._process: subprocess.Popen | None = None
        self._reader: threading.Thread | None = None
        self._lock = threading.Lock()

    def start(self) -> "BridgeProcess":
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self._process = subprocess.Popen(self.command, cwd=self.cwd, stdout=subprocess.PIPE,
                                         stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        return self

    def _read(self) -> None:
        buffer = b""
        stream = self._process.stdout
        while chunk := stream.read1(4096):
            buffer += chunk
            *complete, buffer = re.split(rb"[\r\n]", buffer)
            self._take(complete)
        self._take([buffer])

    def _take(self, raw_lines: list[bytes]) -> None:
        with self._lock:
            for raw in raw_lines:
                line = raw.decode("utf-8", errors="replace").strip()
                if not line:
                    continue
                self.lines.append(line)
                fraction = parse_progress(line)
                if fraction is not None:
                    self.fraction = fraction
            del self.lines[:-_KEEP_LINES]

    def poll(self) -> ProcessState:
        code = self._process.poll()
        if code is not None and self._reader is not None:
            self._reader.join(timeout=1.0)  # the last lines after exit
        with self._lock:
            last = self.lines[-1] if self.lines else ""
            return ProcessState(running=code is None, returncode=code, fraction=self.fraction, last_line=last,
                                cancelled=self.cancelled)

    def cancel(self, grace: float = 5.0) -> int:
        """Terminate (then kill after `grace` seconds); returns the exit code."""
        self.cancelled = True
        if self._process.poll() is None:
            self._process.terminate()
            try:
                self._process.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                self._process.kill()
        return self._process.wait()

    def wait(self, timeout: float | None = None) -> int:
        code = self._process.wait(timeout=timeout)
        if self._reader is not None:
            self._reader.join(timeout=1.0)
        return code

    def tail(self, count: int = 5) -> list[str]:
        with self._lock:
            return self.lines[-count:]
