"""Outputs written so an interrupted run never leaves a half-written file: a temporary file in
the same folder (same file system, same suffix so writers that check it are satisfied), then
``os.replace`` over the target."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Callable


def write_atomically(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(temporary_path)``, then rename the result over ``path``; returns ``path``."""
    path = Path(path).resolve()
    temporary = path.with_name(f".{path.stem}.{os.getpid()}.partial{path.suffix}")
    try:
        write(temporary)
        if not temporary.is_file():
            raise OSError(f"{path}: the writer produced no file")
        os.replace(temporary, path)
    finally:
        if temporary.exists():
            temporary.unlink()
    return path


def write_json(path: str | Path, data) -> Path:
    return write_atomically(path, lambda tmp: tmp.write_text(json.dumps(data, indent=1) + "\n"))
