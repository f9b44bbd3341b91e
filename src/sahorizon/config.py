"""Small helpers shared by every config and registry (policies, attention, tasks, label sources):
strict field checks and the one "did you mean" hint (DESIGN.md, style 6)."""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any


def did_you_mean(name: str, choices: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest choice, or ``""`` when none is close."""
    close = difflib.get_close_matches(name, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_fields(cls: type, data: Mapping[str, Any], where: str | None = None) -> None:
    """Reject keys that are not fields of dataclass ``cls``: a typo must not fall back to a default.

    ``where`` (e.g. ``"tasks.lift."``) names the place in a config file the keys come from.
    """
    if not isinstance(data, Mapping):
        raise TypeError(f"{cls.__name__}.from_dict expects a mapping, got {type(data).__name__}")
    names = [f.name for f in dataclasses.fields(cls)]
    for key in data:
        if key not in names:
            if where is not None:
                raise ValueError(f"{where}{key}: unknown setting{did_you_mean(str(key), names)}; known: {', '.join(names)}")
            raise ValueError(f"{cls.__name__} has no field {key!r}{did_you_mean(key, names)}; fields: {', '.join(names)}")


def check_types(cls: type, data: Mapping[str, Any], where: str = "") -> None:
    """Refuse values of ``data`` (e.g. read from YAML) whose type does not fit dataclass ``cls``'s
    field annotation, naming the key: ``episodes: "ten"`` or ``rules: fixed`` must not reach Python.

    Checks ``int``, ``float`` (an int is fine), ``str``, ``bool``, ``X | None`` and ``tuple[X, ...]``
    (given as a YAML list); fields of other types are left to the class.
    """
    hints = typing.get_type_hints(cls)
    for key, value in data.items():
        if key in hints and not _fits(hints[key], value):
            raise ValueError(f"{where}{key}: expected {_describe(hints[key])}, got {value!r}")


def _fits(hint: Any, value: Any) -> bool:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_fits(a, value) for a in args)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if origin is tuple:
        item = args[0] if args else Any
        return isinstance(value, (list, tuple)) and all(_fits(item, v) for v in value)
    return True


def _describe(hint: Any) -> str:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in args)
    if hint is type(None):
        return "nothing (null)"
    if origin is tuple:
        return f"a list (each {_describe(args[0])})" if args else "a list"
    return {bool: "true or false", int: "a whole number", float: "a number", str: "a string"}.get(hint, str(hint))
