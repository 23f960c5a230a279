"""Progress of long work in Blender: the window manager's progress cursor and the status bar text."""
from __future__ import annotations

import bpy


class ProgressDisplay:
    """``with ProgressDisplay(context, total, "Importing") as p: p.step("cameras")``; safe in background mode.

    An instance is a :data:`~..progress.Progress` callback too: ``p(fraction, message)`` sets the done
    share directly, for the geometry and texturing functions and for background jobs."""

    def __init__(self, context: bpy.types.Context, total: int, label: str):
        self.wm = context.window_manager
        self.workspace = getattr(context, "workspace", None)
        self.total, self.label, self.done = max(int(total), 1), label, 0

    def __enter__(self) -> "ProgressDisplay":
        self.wm.progress_begin(0, self.total)
        return self

    def step(self, text: str, amount: int = 1) -> None:
        self.done = min(self.done + amount, self.total)
        self.wm.progress_update(self.done)
        if self.workspace is not None:
            self.workspace.status_text_set(f"{self.label}: {text} ({self.done}/{self.total})")

    def __call__(self, fraction: float, text: str) -> bool:
        """Set the done share (0..1); True: carry on."""
        self.done = min(max(int(round(fraction * self.total)), 0), self.total)
        self.wm.progress_update(self.done)
        if self.workspace is not None:
            self.workspace.status_text_set(f"{self.label}: {text} ({100 * fraction:.0f} %)")
        return True

    def __exit__(self, *exc) -> None:
        self.wm.progress_end()
        if self.workspace is not None:
            self.workspace.status_text_set(None)
