"""Reading the bridge's JSON documents (manifest.json, workspace.json): one object, faults by field."""
from __future__ import annotations

import json
from pathlib import Path

from ..errors import ReconstructionError


def read_json_object(path: Path, missing: str) -> dict:
    """The top-level object of a JSON file; ``missing`` says what was expected when there is no file."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ReconstructionError(path, f"missing: expected {missing}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ReconstructionError(path, f"not readable as JSON: {error}") from None
    if not isinstance(data, dict):
        raise ReconstructionError(path, "expected a JSON object at the top level")
    return data


def field_error(path: Path, field: str, expected: str, got=None) -> ReconstructionError:
    shown = "" if got is None else f", got {got!r}"
    return ReconstructionError(path, f"expected {expected}{shown}", field=field)
