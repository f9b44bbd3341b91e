"""Scripted experts, one per task, in one explicit mapping."""

from __future__ import annotations

import difflib

from sahorizon.experts.base import Expert, ExpertNoise
from sahorizon.experts.can import CanExpert
from sahorizon.experts.lift import LiftExpert
from sahorizon.experts.square import SquareExpert
from sahorizon.experts.tool_hang import ToolHangExpert

EXPERTS: dict[str, type[Expert]] = {
    "lift": LiftExpert,
    "can": CanExpert,
    "square": SquareExpert,
    "tool_hang": ToolHangExpert,  # best attempt: see README for its measured success
}


def get_expert(task: str, noise: ExpertNoise | None = None) -> Expert:
    if task not in EXPERTS:
        close = difflib.get_close_matches(task, list(EXPERTS), n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise KeyError(f"no scripted expert for task {task!r}; have: {', '.join(EXPERTS)}.{hint}")
    return EXPERTS[task](noise)


__all__ = ["EXPERTS", "Expert", "ExpertNoise", "get_expert"]
