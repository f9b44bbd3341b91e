"""Small helpers shared by every config and registry (policies, attention, tasks, label sources):
strict field checks and the one "did you mean" hint (DESIGN.md, style 6)."""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Iterable, Mapping
from typing import Any


def did_you_mean(name: str, choices: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest choice, or ``""`` when none is close."""
    close = difflib.get_close_matches(name, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_fields(cls: type, data: Mapping[str, Any]) -> None:
    """Reject keys that are not fields of dataclass ``cls``: a typo must not fall back to a default."""
    if not isinstance(data, Mapping):
        raise TypeError(f"{cls.__name__}.from_dict expects a mapping, got {type(data).__name__}")
    names = [f.name for f in dataclasses.fields(cls)]
    for key in data:
        if key not in names:
            raise ValueError(f"{cls.__name__} has no field {key!r}{did_you_mean(key, names)}; fields: {', '.join(names)}")
