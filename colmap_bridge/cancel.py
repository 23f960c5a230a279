"""Cooperative cancellation: Ctrl-C (or a UI's cancel button) stops long stages cleanly."""
from __future__ import annotations

import contextlib
import signal
import threading


class Cancelled(Exception):
    """Raised between stages once cancellation was requested; outputs stay as they were."""


class CancelToken:
    def __init__(self):
        self._event = threading.Event()
        self._colmap = None

    def cancel(self) -> None:
        self._event.set()
        if self._colmap is not None:
            self._colmap.cancel()

    @property
    def cancelled(self) -> bool:
        return self._event.is_set()

    def check(self) -> None:
        if self.cancelled:
            raise Cancelled("cancelled")

    def colmap(self):
        """A pycolmap.CancellationToken tied to this one, for passing into pycolmap calls."""
        import pycolmap

        if self._colmap is None:
            self._colmap = pycolmap.CancellationToken()
            if self.cancelled:
                self._colmap.cancel()
        return self._colmap


@contextlib.contextmanager
def cancel_on_sigint(token: CancelToken):
    """While active, Ctrl-C cancels ``token`` instead of raising inside C++ code."""
    if threading.current_thread() is not threading.main_thread():
        yield token
        return
    previous = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, lambda *_: token.cancel())
    try:
        yield token
    finally:
        signal.signal(signal.SIGINT, previous)
