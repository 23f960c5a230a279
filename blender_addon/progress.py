"""Progress of long work, one type for every caller: ``progress(fraction, message) -> bool | None``.

``fraction`` is the done share of the whole call (0..1), ``message`` a short stage name. A
callback that returns False asks the work to stop: it does at its next stage by raising
:class:`~.errors.Cancelled`, before anything was changed. Callbacks: :func:`console` (the CLI),
``blender.progress.ProgressDisplay`` (the window manager's cursor and the status bar, for
operators) and ``blender.jobs.BackgroundJob`` (records the share for a modal operator's timer).
"""
from __future__ import annotations

import sys
from typing import Callable, Optional

from .errors import Cancelled

Progress = Callable[[float, str], Optional[bool]]


def checked(progress: Progress | None, what: str = "") -> Callable[[float, str], None]:
    """A ``step(fraction, message)`` that reports to ``progress`` and raises Cancelled when it
    returned False (``"<what> cancelled at: <message>"``, or the bare message)."""
    def step(fraction: float, message: str) -> None:
        if progress is not None and progress(fraction, message) is False:
            raise Cancelled(f"{what} cancelled at: {message}" if what else message)
    return step


def part(progress: Progress | None, start: float, stop: float, prefix: str = "") -> Progress | None:
    """The share ``start..stop`` of a larger job: 0..1 of a sub-stage maps onto it, messages get
    ``prefix``. None stays None (no progress wanted)."""
    if progress is None:
        return None

    def sub(fraction: float, message: str) -> bool | None:
        return progress(start + (stop - start) * fraction, f"{prefix}{message}")
    return sub


def console(fraction: float, message: str) -> bool:
    """The CLI's callback: one line per stage on stderr (stdout keeps the results)."""
    print(f"  {100 * fraction:5.1f} %  {message}", file=sys.stderr, flush=True)
    return True
