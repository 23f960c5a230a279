"""The one error type of the texturing and export code: text a user can act on."""
from __future__ import annotations

from pathlib import Path


class TexturingError(ValueError):
    """Bad input to texturing/export; names the file and field when known."""

    def __init__(self, message: str, *, file: str | Path | None = None, field: str | None = None):
        self.file = Path(file) if file is not None else None
        self.field = field
        where = ": ".join(str(p) for p in (file, field) if p is not None)
        super().__init__(f"{where}: {message}" if where else message)
