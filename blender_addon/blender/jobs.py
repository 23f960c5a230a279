"""Work that can run in a thread beside Blender's event loop while a modal operator shows its
progress and listens for Esc.

A job reads everything it needs from Blender when it is made (main thread), does only numpy work
in :meth:`BackgroundJob.run` (any thread), and writes back in its own ``apply`` (main thread).
Cancelling before ``apply`` leaves the scene as it was.

Work of several jobs with Blender steps between them (``process``) is a generator of
:class:`Stage` s: it yields each job before it runs and goes on (main thread) once the job is
done. :func:`run_stages` drives it in this thread; the operators' modal handler drives the same
generator with each job in a thread.
"""
from __future__ import annotations

import threading
from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import TypeVar

from ..errors import Cancelled
from ..progress import Progress, part

T = TypeVar("T")


class BackgroundJob:
    """Subclasses implement ``work(step)``, calling ``step(fraction, message)`` between stages; a
    False return means "stop" and the work raises :class:`~..errors.Cancelled`."""

    name = "job"

    def __init__(self):
        self.fraction, self.message = 0.0, "starting"
        self.error: BaseException | None = None
        self._cancel = threading.Event()
        self._thread: threading.Thread | None = None

    def work(self, step: Callable[[float, str], bool]) -> None:
        raise NotImplementedError

    def run(self, progress: Progress | None = None) -> "BackgroundJob":
        """The whole work, blocking; raises Cancelled when cancel() was called or ``progress``
        returned False."""
        def step(fraction: float, message: str) -> bool:
            self.fraction, self.message = fraction, message
            if progress is not None and progress(fraction, message) is False:
                self._cancel.set()
            return not self._cancel.is_set()

        self.work(step)
        self.fraction, self.message = 1.0, "done"
        return self

    def start(self) -> "BackgroundJob":
        def target():
            try:
                self.run()
            except BaseException as error:  # handed to the main thread by finished()
                self.error = error

        self._thread = threading.Thread(target=target, name=f"colmap_bridge {self.name}", daemon=True)
        self._thread.start()
        return self

    def cancel(self) -> None:
        self._cancel.set()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set() or isinstance(self.error, Cancelled)

    def finished(self) -> bool:
        """True once the thread is done; re-raises an error it met (other than cancelling)."""
        if self._thread is not None and self._thread.is_alive():
            return False
        if self.error is not None and not isinstance(self.error, Cancelled):
            raise self.error
        return True


@dataclass(frozen=True)
class Stage:
    """A job of a longer run, the share ``start..stop`` of the run's progress it covers and the
    prefix of its progress messages."""

    job: BackgroundJob
    start: float = 0.0
    stop: float = 1.0
    prefix: str = ""

    def progress(self, progress: Progress | None) -> Progress | None:
        """``progress`` of the whole run as the job's own 0..1 callback."""
        return part(progress, self.start, self.stop, self.prefix)


Stages = Generator[Stage, None, T]


def run_stages(stages: Stages[T], progress: Progress | None = None) -> T:
    """Run every job of ``stages`` in this thread; returns what the generator returns. On an
    error or Cancelled the generator is closed, so its cleanup (``finally``, ``with``) runs."""
    try:
        stage = next(stages)
        while True:
            stage.job.run(stage.progress(progress))
            stage = stages.send(None)
    except StopIteration as done:
        return done.value
    finally:
        stages.close()
