"""Which dense matchers are installed, and running each as a stage over a workspace."""
from __future__ import annotations

import dataclasses
import importlib
from pathlib import Path

from ..errors import BridgeError
from ..fusion.sources import MATCHERS, PATCHMATCH, SEEDGROW

SEEDGROW_MODULE = "colmap_bridge.mvs.seedgrow"


def _seedgrow_module():
    try:
        return importlib.import_module(SEEDGROW_MODULE)
    except ModuleNotFoundError as e:
        if e.name != SEEDGROW_MODULE:
            raise  # the matcher is there but something it needs is not: say so
        return None


def available_matchers() -> tuple[str, ...]:
    return (PATCHMATCH, SEEDGROW) if _seedgrow_module() is not None else (PATCHMATCH,)


def parse_matchers(text: str | tuple[str, ...] | list[str] | None) -> tuple[str, ...]:
    """'patchmatch,seedgrow' -> a checked tuple; None = every installed matcher."""
    if text is None:
        return available_matchers()
    names = tuple(n.strip() for n in (text.split(",") if isinstance(text, str) else text) if n.strip())
    unknown = [n for n in names if n not in MATCHERS]
    if unknown or not names:
        raise BridgeError(f"unknown matcher {unknown[0] if unknown else '(none)'!r}, expected a comma list of "
                          f"{', '.join(MATCHERS)}", field="matchers")
    if len(set(names)) != len(names):
        raise BridgeError(f"matcher listed twice in {','.join(names)!r}", field="matchers")
    if SEEDGROW in names and _seedgrow_module() is None:
        raise BridgeError(f"the seed-and-grow matcher ({SEEDGROW_MODULE}) is not installed; use --matchers "
                          f"{PATCHMATCH}", field="matchers")
    return names


def seedgrow_options(overrides: dict, max_image_size: int):
    """SeedGrowOptions with ``overrides``, and the pipeline's image size where the matcher takes one."""
    module = _seedgrow_module()
    options = module.SeedGrowOptions()
    fields = {f.name for f in dataclasses.fields(options)} if dataclasses.is_dataclass(options) else set()
    unknown = [k for k in overrides if k not in fields]
    if unknown:
        raise BridgeError(f"unknown seed-and-grow option {unknown[0]!r}", field="seedgrow")
    changes = dict(overrides)
    if "max_image_size" in fields and max_image_size > 0 and "max_image_size" not in overrides:
        changes["max_image_size"] = max_image_size
    return dataclasses.replace(options, **changes) if changes else options


def run_seedgrow(workspace: Path, options, *, progress: bool, cancel) -> None:
    _seedgrow_module().seed_grow(workspace, options, progress=progress, cancel=cancel)


def options_dict(options) -> dict:
    return dataclasses.asdict(options) if dataclasses.is_dataclass(options) else {"repr": repr(options)}
