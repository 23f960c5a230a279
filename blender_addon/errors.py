"""The add-on's errors: one family for bad input, one exception for a stop on request.

Every error a user can cause derives from :class:`AddonError` and reads
``<file>: field '<field>': <what is wrong, and what was expected>`` on one line (the bridge's
errors read the same way). The CLI prints it and exits 2; an operator reports it and cancels.
The subclass says which boundary refused the input. Mistakes in calls from code (a wrong array
shape, an impossible option value) stay plain ``ValueError``s.
"""
from __future__ import annotations

from pathlib import Path


class AddonError(Exception):
    """Base of every error the add-on raises for bad input; names the file and field when known."""

    def __init__(self, message: str, *, file: str | Path | None = None, field: str | None = None):
        self.file = Path(file) if file is not None else None
        self.field = field
        self.message = message
        super().__init__(self._format())

    def _format(self) -> str:
        where = [str(self.file)] if self.file is not None else []
        if self.field:
            where.append(f"field '{self.field}'")
        text = ": ".join([*where, self.message])
        return " ".join(text.split())  # always one line


class ReconstructionError(AddonError):
    """A file the add-on reads (manifest.json, workspace.json, a COLMAP model, a PLY) that cannot be
    used as it is. The file comes first because every such error has one."""

    def __init__(self, file: str | Path, message: str, *, field: str | None = None):
        super().__init__(message, file=file, field=field)

    @property
    def path(self) -> Path:
        return self.file


class TexturingError(AddonError):
    """Input the texturing or the export cannot work with (cameras, photos, texture files)."""


class SceneError(AddonError):
    """Blender data a step cannot work on (an object that was not imported, in Edit Mode, scaled
    unevenly, not baked yet)."""


class UsageError(AddonError):
    """A request that cannot be carried out as given: a CLI argument or an operator setting
    (``field`` is the argument or setting as the user wrote it, e.g. ``-o``)."""


class Cancelled(Exception):
    """Raised between stages once a progress callback returned False (or a job was cancelled);
    nothing was changed. Not an :class:`AddonError`: nothing was wrong with the input."""
