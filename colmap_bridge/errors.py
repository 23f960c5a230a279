"""One error type per boundary; each names the file, the field and what was expected.

The CLI prints ``str(error)`` on one line and exits with code 2; nothing else of the
error reaches the user, so the message must stand on its own.
"""
from __future__ import annotations

from pathlib import Path


class BridgeError(Exception):
    """Base of every error the bridge raises for bad input."""

    def __init__(self, message: str, *, file: str | Path | None = None, field: str | None = None):
        self.file = Path(file) if file is not None else None
        self.field = field
        self.message = message
        super().__init__(self._format())

    def _format(self) -> str:
        where = []
        if self.file is not None:
            where.append(str(self.file))
        if self.field:
            where.append(f"field '{self.field}'")
        prefix = ": ".join(where)
        text = f"{prefix}: {self.message}" if prefix else self.message
        return " ".join(text.split())  # always one line


class CalibrationError(BridgeError):
    """A calibration file cannot be read or describes an impossible camera."""


class CaptureError(BridgeError):
    """The capture folder (images, frames, camera names) is inconsistent."""


class RigError(BridgeError):
    """The rig description (roles, pairs) is invalid."""


class WorkspaceError(BridgeError):
    """A COLMAP workspace is missing, partial or inconsistent."""


class OptionsError(BridgeError):
    """An option has a value it cannot take (raised by the options' ``validate()``, before any work)."""
