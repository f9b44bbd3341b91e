"""``sahorizon eval --remote URL``: simulated episodes whose chunks and T_a come from a policy server.

The robot side is the simulator here: each episode runs the ordinary executor with a
:class:`~sahorizon.serving.remote.RemotePolicy` and :class:`~sahorizon.serving.remote.ServerHorizon`,
seeded as the in-process evaluation is (``episode_generator``), so the same server weights give
the same successes and T_a sequences as ``rollout`` in process. Rows are appended as episodes
finish (JSON lines, resumable); they name the server's checkpoint and rule by content identity.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sahorizon.evaluation.evaluate import EvalSummary, resume_rows, summarize
from sahorizon.evaluation.results import EpisodeRow
from sahorizon.progress import Progress
from sahorizon.serving.client import PolicyClient
from sahorizon.serving.remote import RemotePolicy, ServerHorizon


def remote_identity(task: str, metadata: dict[str, Any], max_steps: int | None) -> dict[str, Any]:
    """What two remote evaluations must share for their rows to be one: the server's models and rule."""
    return {"remote": True, "task": task, "policy": metadata.get("policy"), "model_ids": metadata.get("model_ids"),
            "rule": metadata.get("rule"), "max_steps": max_steps}


def evaluate_remote(url: str, task: str, seeds: list[int], out: Path, progress: Progress | None = None,
                    max_steps: int | None = None, overwrite: bool = False) -> tuple[EvalSummary, list[EpisodeRow]]:
    """Run the seeds not yet in ``out`` through the server at ``url`` (one connection, in order)."""
    from sahorizon.envs.disturbance import make_env
    from sahorizon.evaluation.rollout import rollout

    with PolicyClient(url) as client:
        served = client.metadata.get("task")
        if served is not None and served != task:
            raise ValueError(f"{url} serves a {served} policy, not {task}")
        policy, rule = RemotePolicy(client), ServerHorizon()

        def run(todo: list[int]) -> Iterator[EpisodeRow]:
            env = make_env(task, None, policy.spec.cameras, policy.spec.image_size)  # a vision policy's cameras
            for seed in todo:
                yield EpisodeRow.of(rollout(env, policy, rule, seed, max_steps), spec={"task": task, "remote": url})

        rows = resume_rows(out, remote_identity(task, client.metadata, max_steps), seeds, run, progress, overwrite)
    return summarize(rows), rows
