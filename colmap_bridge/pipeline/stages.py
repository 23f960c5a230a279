"""Stage runner: each stage is a function from files on disk to files on disk.

Beside a frame's outputs, ``stages/<stage>.json`` records what a finished stage read (content
digests of its input files), the parameters it ran with, and digests of what it wrote. A stage
is skipped when all three still hold; ``force`` redoes it. The record is rewritten as
"running" before a stage starts, so an interrupted stage is never taken for finished; stages
that keep finished pieces (PatchMatch's per-image maps) may resume only when the interrupted
run had the same inputs and parameters.

Digests are remembered in ``stages/digests.json`` beside what identifies the version of the file
they were taken of (size, modification and change times in ns, inode): a file whose four are
unchanged is not read again, so checking a finished frame costs a few ``stat`` calls instead of
hashing every map. The change time cannot be set from user space and moves on every write or
rename, so a rewritten file is always hashed again; a file changed less than RACY_NS before its
digest is not remembered (a write in the same clock tick would leave the four unchanged).
"""
from __future__ import annotations

import hashlib
import json
import resource
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from .. import __version__, atomic
from ..cancel import CancelToken

RECORD_DIR = "stages"
RECORD_FORMAT = 1
DIGEST_CACHE = "digests.json"
RACY_NS = 1_000_000_000


def cpu_seconds() -> float:
    """CPU time of this process (all its threads) and of its waited-for children."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def file_digest(path: Path) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


class DigestCache:
    """sha256 of files, reused while a file's (size, mtime_ns, ctime_ns, inode) stay the same."""

    def __init__(self, path: Path | None = None):
        self.path = path
        self.dirty = False
        self.entries: dict[str, list] = {}
        if path is not None:
            try:
                self.entries = json.loads(path.read_text())
            except (FileNotFoundError, json.JSONDecodeError):
                pass

    def digest(self, path: Path, key: str) -> str:
        st = path.stat()
        ident = [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]
        old = self.entries.get(key)
        if old is not None and old[:4] == ident:
            return old[4]
        digest = file_digest(path)
        if time.time_ns() - max(st.st_mtime_ns, st.st_ctime_ns) > RACY_NS:
            self.entries[key] = ident + [digest]
            self.dirty = True
        elif old is not None:
            del self.entries[key]
            self.dirty = True
        return digest

    def save(self) -> None:
        if self.dirty and self.path is not None:
            atomic.write_text(self.path, json.dumps(self.entries) + "\n")
            self.dirty = False


def digest_paths(paths: Iterable[Path], root: Path, cache: DigestCache | None = None) -> dict[str, str | None]:
    """{path relative to root: sha256} for files, and for every file under folders; None if missing."""
    cache = cache or DigestCache()
    out: dict[str, str | None] = {}
    for p in sorted({Path(p) for p in paths}):
        files = sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p]
        for q in files:
            key = _relative(q, root)
            out[key] = cache.digest(q, key) if q.is_file() else None
    return out


def _relative(path: Path, root: Path) -> str:
    try:
        return Path(path).resolve().relative_to(Path(root).resolve()).as_posix()
    except ValueError:
        return Path(path).resolve().as_posix()


@dataclass
class StageResult:
    name: str
    ran: bool
    seconds: float
    stats: dict = field(default_factory=dict)
    cpu_seconds: float = 0.0  # beside the wall time: on a shared machine it says what the stage cost


class StageRunner:
    """Runs one frame's stages under ``root``; ``force`` is True (every stage) or a set of stage names."""

    def __init__(self, root: Path, *, force: bool | Iterable[str] = False, cancel: CancelToken | None = None,
                 log: Callable[[str], None] | None = None):
        self.root = Path(root)
        self.force = force if isinstance(force, bool) else set(force)
        self.cancel = cancel or CancelToken()
        self.log = log or (lambda _: None)
        self.results: list[StageResult] = []
        self.digests = DigestCache(self.root / RECORD_DIR / DIGEST_CACHE)

    def record_path(self, name: str) -> Path:
        return self.root / RECORD_DIR / f"{name}.json"

    def read_record(self, name: str) -> dict | None:
        try:
            return json.loads(self.record_path(name).read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return None

    def _forced(self, name: str) -> bool:
        return self.force is True or (isinstance(self.force, set) and name in self.force)

    def run(self, name: str, fn: Callable[..., dict | None], *, inputs: list[Path], params: dict,
            outputs: list[Path] | Callable[[], list[Path]]) -> StageResult:
        """Run ``fn(resume=bool)`` unless its record says the same inputs and parameters made the
        outputs that are there now. ``outputs`` may be a callable when only the stage knows them."""
        self.cancel.check()
        key = {"bridge_version": __version__, "params": _jsonable(params),
               "inputs": digest_paths(inputs, self.root, self.digests)}
        old = self.read_record(name)
        forced = self._forced(name)
        if (not forced and old and old.get("status") == "done" and old.get("key") == key
                and digest_paths([self.root / p for p in old.get("outputs", {})], self.root,
                                 self.digests) == old["outputs"]):
            self.digests.save()
            self.log(f"{name}: unchanged, skipped")
            result = StageResult(name, False, 0.0, old.get("stats", {}))
            self.results.append(result)
            return result
        self.digests.save()
        resume = bool(not forced and old and old.get("status") == "running" and old.get("key") == key)
        self._write(name, {"format": RECORD_FORMAT, "stage": name, "status": "running", "key": key})
        self.log(f"{name}: running" + (" (resuming)" if resume else ""))
        t0, c0 = time.perf_counter(), cpu_seconds()
        stats = fn(resume=resume) or {}
        seconds, cpu = time.perf_counter() - t0, cpu_seconds() - c0
        outs = outputs() if callable(outputs) else outputs
        self._write(name, {"format": RECORD_FORMAT, "stage": name, "status": "done", "key": key, "seconds": seconds,
                           "cpu_seconds": cpu,
                           "outputs": digest_paths(outs, self.root, self.digests), "stats": _jsonable(stats)})
        self.digests.save()
        self.log(f"{name}: done in {seconds:.1f} s")
        result = StageResult(name, True, seconds, stats, cpu)
        self.results.append(result)
        return result

    def _write(self, name: str, record: dict) -> None:
        atomic.write_text(self.record_path(name), json.dumps(record, indent=1) + "\n")


def _jsonable(value):
    """Parameters and statistics as plain JSON (paths as strings, tuples as lists)."""
    return json.loads(json.dumps(value, default=str))
