"""Scripted experts, one per task, in one explicit mapping."""

from __future__ import annotations

from sahorizon.config import did_you_mean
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
        raise KeyError(f"no scripted expert for task {task!r}{did_you_mean(str(task), EXPERTS)}; "
                       f"have: {', '.join(EXPERTS)}")
    return EXPERTS[task](noise)


__all__ = ["EXPERTS", "Expert", "ExpertNoise", "get_expert"]
