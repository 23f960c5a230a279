"""What one frame cost a worker: peak memory, bytes read and written, CPU time.

On Linux the process's peak resident size is reset before each frame (``/proc/self/clear_refs``), so
the high-water mark belongs to that frame, not to the worker's life; elsewhere it is the process's
peak so far.
"""
from __future__ import annotations

import resource
import sys
import time
from pathlib import Path


def _proc(name: str) -> Path:
    return Path("/proc/self") / name


def reset_peak_memory() -> bool:
    try:
        _proc("clear_refs").write_text("5")  # 5: reset the peak RSS (VmHWM) to the current RSS
        return True
    except OSError:
        return False


def peak_memory_mb() -> float:
    try:
        for line in _proc("status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024.0 * 1024.0) if sys.platform == "darwin" else peak / 1024.0


def io_counters() -> dict[str, int]:
    """Bytes this process passed through read and write calls (page cache included), Linux only."""
    try:
        fields = dict(line.split(": ") for line in _proc("io").read_text().splitlines())
        return {"read": int(fields["rchar"]), "written": int(fields["wchar"])}
    except (OSError, KeyError, ValueError):
        return {}


class Meter:
    """Wall, CPU, peak memory and I/O of a block of work in this process."""

    def __enter__(self) -> "Meter":
        self.exact_peak = reset_peak_memory()
        self._io = io_counters()
        self._cpu = time.process_time()
        self.started = time.time()
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc) -> None:
        self.wall_s = time.perf_counter() - self._t0
        self.finished = time.time()
        self.cpu_s = time.process_time() - self._cpu
        self.peak_mb = peak_memory_mb()
        io = io_counters()
        self.io = {k: io[k] - self._io[k] for k in io if k in self._io}

    def to_dict(self) -> dict:
        return {"wall_s": round(self.wall_s, 3), "cpu_s": round(self.cpu_s, 3), "peak_rss_mb": round(self.peak_mb, 1),
                "peak_is_per_frame": self.exact_peak, "io_bytes": self.io,
                "started": round(self.started, 3), "finished": round(self.finished, 3)}


def tree_bytes(*paths: Path) -> int:
    total = 0
    for path in paths:
        path = Path(path)
        if path.is_file():
            total += path.stat().st_size
        elif path.is_dir():
            total += sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return total
