"""The checks behind every options object's ``validate()`` (as pycolmap's ``check()``).

``validate()`` raises :class:`~colmap_bridge.errors.OptionsError` naming the field and what it
expects, before any work starts; the library's entry points call it first, so the command line
exits with code 2 and one line. "Automatic" (from the data, or no limit) is always ``None``.
"""
from __future__ import annotations

import dataclasses
import enum
import math
import types
import typing
from pathlib import Path

import numpy as np

from .errors import OptionsError


def _describe(hint) -> str:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in typing.get_args(hint))
    if hint is type(None):
        return "None"
    if origin is tuple:
        return f"a tuple of {_describe(typing.get_args(hint)[0])}"
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return "one of " + ", ".join(repr(m.value) for m in hint)
    names = {bool: "true/false", int: "an integer", float: "a number", str: "a string", Path: "a path",
             dict: "an object", list: "a list"}
    return names.get(origin or hint, getattr(hint, "__name__", str(hint)))


def _matches(value, hint) -> bool:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_matches(value, a) for a in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, (bool, np.bool_))
    if hint is int:
        return isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    if hint is float:
        return (isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
                and not math.isnan(value))
    if hint is str:
        return isinstance(value, str)
    if hint is Path:
        return isinstance(value, (str, Path))
    if origin is tuple:
        args = typing.get_args(hint)
        return isinstance(value, (tuple, list)) and all(_matches(v, args[0]) for v in value)
    if origin in (dict, list):
        return isinstance(value, origin)
    if isinstance(hint, type):
        if issubclass(hint, enum.Enum):
            return isinstance(value, hint) or value in {m.value for m in hint}
        return isinstance(value, hint)
    return True


def check_fields(options, prefix: str = "") -> None:
    """Every field has its annotated type; nested options are validated too (fields named a.b)."""
    hints = typing.get_type_hints(type(options))
    for f in dataclasses.fields(options):
        value = getattr(options, f.name)
        if not _matches(value, hints[f.name]):
            raise OptionsError(f"expected {_describe(hints[f.name])}, got {value!r}", field=prefix + f.name)
        if dataclasses.is_dataclass(value) and hasattr(value, "validate"):
            try:
                value.validate()
            except OptionsError as e:
                raise OptionsError(e.message, field=f"{prefix}{f.name}.{e.field}") from None


def require(ok: bool, field: str, expected: str, value) -> None:
    if not ok:
        raise OptionsError(f"expected {expected}, got {value!r}", field=field)


def at_least(options, minimum: float, *names: str) -> None:
    for name in names:
        value = getattr(options, name)
        require(value is None or value >= minimum, name, f"at least {minimum:g}", value)


def positive(options, *names: str) -> None:
    """Each field is > 0 (or None where None is allowed)."""
    for name in names:
        value = getattr(options, name)
        require(value is None or value > 0, name, "a positive value" + (" or None" if value is None else ""), value)


def within(options, name: str, lo: float, hi: float) -> None:
    value = getattr(options, name)
    require(value is None or lo <= value <= hi, name, f"a value from {lo:g} to {hi:g}", value)


def image_size(options, name: str = "max_image_size") -> None:
    value = getattr(options, name)
    require(value is None or value >= 16, name, "a longest image side of at least 16 px, or None for full size "
            "(COLMAP's -1 is None here)", value)


def size_or_none(value: int | None) -> int | None:
    """COLMAP's spelling of "no limit" (-1, or 0) -> None, at the boundaries (command line, parameter files)."""
    return None if value is None or value <= 0 else value
