"""How far a batch has got: frames done / failed / running, from the workers' events, as ``Update``s of
one "batch" task over frames (the command line draws it as a tqdm bar with its ETA)."""
from __future__ import annotations

import threading

from ..progress import Progress, Update

TASK = "batch"
RUNNING_STATES = {"running", "delivering"}
FINISHED_STATES = {"done", "failed"}


class FrameProgress:
    """Counts frames by state; ``event`` is called from the client's event thread."""

    def __init__(self, frames: list[str], progress: Progress | None):
        self._lock = threading.Lock()
        self.progress = progress
        self.state = dict.fromkeys(frames, "queued")
        self._send()

    def event(self, message: dict) -> None:
        key, state = message.get("frame"), message.get("state")
        with self._lock:
            if key in self.state and self.state[key] not in FINISHED_STATES and state in RUNNING_STATES:
                self.state[key] = state
                self._send()

    def finish(self, key: str, failed: bool) -> None:
        with self._lock:
            if self.state.get(key) not in FINISHED_STATES:
                self.state[key] = "failed" if failed else "done"
                self._send()

    def counts(self) -> dict[str, int]:
        with self._lock:
            states = list(self.state.values())
        return {s: states.count(s) for s in ("done", "failed", "queued")} | {
            "running": sum(s in RUNNING_STATES for s in states)}

    def _send(self) -> None:
        if self.progress is None:
            return
        states = list(self.state.values())
        finished = sum(s in FINISHED_STATES for s in states)
        running = sum(s in RUNNING_STATES for s in states)
        self.progress(Update(TASK, finished, len(states), f"done {states.count('done')}, failed "
                                                          f"{states.count('failed')}, running {running}", "frame"))
