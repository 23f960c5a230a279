"""The one error type of the import boundary: a message a user can act on, naming the file."""
from __future__ import annotations

from pathlib import Path


class ReconstructionError(Exception):
    """A reconstruction (manifest, COLMAP model, PLY) that cannot be imported as it is.

    `str(error)` reads "<file>: <what is wrong, and what was expected>".
    """

    def __init__(self, path: str | Path, message: str):
        self.path = Path(path)
        self.message = message
        super().__init__(f"{self.path}: {message}")
