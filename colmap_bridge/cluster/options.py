"""What ``batch`` can be told beyond ``reconstruct``'s options: where the frames run and what follows them."""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import BridgeError

DEFAULT_RETRIES = 2
# {python}: the worker's interpreter; {frame_dir}: OUT/frame_<key> (a one-frame output folder with its own
# manifest.json); {frame}: the key; {target}: DELIVER/frame_<key>
DEFAULT_DELIVER_COMMAND = "{python} -m blender_addon process {frame_dir} -o {target} --frames {frame}"
_RANGE = re.compile(r"^(\w+)-(\w+)$")


@dataclass(frozen=True, kw_only=True)
class BatchOptions:
    frames: str | tuple[str, ...] | None = None  # a spec ("000-099,120") or keys; None = every frame
    scheduler: str | None = None  # a Dask scheduler address; None = a LocalCluster on this machine
    workers: int | None = None  # LocalCluster workers; None = from the cores and the frame count
    threads_per_worker: int | None = None  # threads one frame uses (numba, OpenMP, BLAS, OpenCV)
    retries: int = DEFAULT_RETRIES  # more attempts for a frame that raised or whose worker died
    deliver: str | Path | None = None  # DELIVER folder: the add-on's process per frame into DELIVER/frame_<key>
    deliver_command: str = DEFAULT_DELIVER_COMMAND
    deliver_args: tuple[str, ...] = ()  # appended to the deliver command (e.g. --resolution 1024)
    force_deliver: bool = False  # redo deliverables that are up to date (also done by force=True in the options)

    def validate(self) -> "BatchOptions":
        for name in ("workers", "threads_per_worker"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or value < 1):
                raise BridgeError(f"expected a whole number >= 1, got {value!r}", field=name)
        if not isinstance(self.retries, int) or self.retries < 0:
            raise BridgeError(f"expected a whole number >= 0, got {self.retries!r}", field="retries")
        if self.scheduler is not None and self.workers is not None:
            raise BridgeError("a scheduler's workers are started where it runs; give --workers without --scheduler",
                              field="workers")
        if self.deliver is not None:
            missing = [f for f in ("{frame_dir}", "{target}") if f not in self.deliver_command]
            if missing:
                raise BridgeError(f"the command must contain {missing[0]}", field="deliver_command")
        return self


def select_frames(spec: str | tuple[str, ...] | list[str] | None, keys: list[str], *, root: Path) -> tuple[str, ...]:
    """Frame keys chosen by ``spec``: comma-separated keys and inclusive ranges ``first-last``, by number
    where keys are numbers ("7" is "007", "0-9" is "000".."009"); None = every key, in capture order."""
    if spec is None:
        return tuple(keys)
    parts = [p.strip() for p in (spec.split(",") if isinstance(spec, str) else spec) if str(p).strip()]
    if not parts:
        raise BridgeError("no frames chosen", file=root, field="frames")
    chosen: set[str] = set()
    for part in parts:
        part = str(part)
        if part in keys:
            chosen.add(part)
            continue
        if part.isdigit() and (same := [k for k in keys if k.isdigit() and int(k) == int(part)]):
            chosen.update(same)  # "7" is frame "007"
            continue
        m = _RANGE.match(part)
        if m is None:
            raise BridgeError(f"no frame {part!r} (the capture has {_span(keys)})", file=root, field="frames")
        lo, hi = m.groups()
        if lo.isdigit() and hi.isdigit():
            hit = [k for k in keys if k.isdigit() and int(lo) <= int(k) <= int(hi)]
        else:
            hit = [k for k in keys if (len(lo), lo) <= (len(k), k) <= (len(hi), hi)]
        if not hit:
            raise BridgeError(f"range {part!r} holds no frame (the capture has {_span(keys)})", file=root, field="frames")
        chosen.update(hit)
    return tuple(k for k in keys if k in chosen)


def _span(keys: list[str]) -> str:
    return ", ".join(keys) if len(keys) <= 6 else f"{len(keys)} frames, {keys[0]} .. {keys[-1]}"
