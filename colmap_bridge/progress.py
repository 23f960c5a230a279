"""Progress of long work, one way for every stage: the work calls a ``Progress`` with an
:class:`Update`; the command line draws updates as tqdm bars (:class:`TqdmProgress`), a UI or a
cluster scheduler can do what it likes with them. ``None`` means nobody is watching.

    with TqdmProgress() as progress:
        reconstruct("capture/", "out/", progress=progress)
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Update:
    task: str  # what is running: "import-rig", "patch-match", "seed-and-grow", "frame 000"
    done: int  # steps finished
    total: int
    item: str = ""  # the step under way
    unit: str = "step"


Progress = Callable[[Update], None]


class Steps:
    """A task's step counter that reports to ``progress`` (may be None)."""

    def __init__(self, progress: Progress | None, task: str, total: int, unit: str = "step"):
        self.progress, self.task, self.total, self.unit = progress, task, total, unit
        self.done = 0

    def _send(self, item: str) -> None:
        if self.progress is not None:
            self.progress(Update(self.task, self.done, self.total, item, self.unit))

    def start(self, item: str) -> None:
        """Step ``item`` begins."""
        self._send(item)

    def at(self, index: int, item: str) -> None:
        """Step number ``index`` (0-based), ``item``, begins: those before it are done."""
        self.done = index
        self._send(item)

    def advance(self, n: int = 1, item: str = "") -> None:
        self.done = min(self.done + n, self.total)
        self._send(item)

    def finish(self, item: str = "") -> None:
        self.done = self.total
        self._send(item)


class TqdmProgress:
    """One tqdm bar per running task (nested tasks below the outer one); a bar closes when its task
    is done. Use as a context manager, so bars of an interrupted run are closed too."""

    def __init__(self, disable: bool | None = False):
        """``disable``: True no bars, None no bars unless stderr is a terminal (tqdm's rule)."""
        self.disable = disable
        self._bars: dict = {}

    def __call__(self, update: Update) -> None:
        from tqdm import tqdm

        bar = self._bars.get(update.task)
        if bar is None:
            bar = self._bars[update.task] = tqdm(total=update.total, desc=update.task, unit=update.unit,
                                                 leave=not self._bars, disable=self.disable)
        bar.total = update.total
        bar.n = update.done
        if update.item:  # a step's end keeps showing what it was
            bar.set_postfix_str(update.item, refresh=False)
        bar.refresh()
        if update.done >= update.total:
            bar.close()
            del self._bars[update.task]

    def close(self) -> None:
        for bar in reversed(list(self._bars.values())):
            bar.close()
        self._bars.clear()

    def __enter__(self) -> "TqdmProgress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
