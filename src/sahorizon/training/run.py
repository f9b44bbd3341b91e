"""A policy training run's folder, shared by ``train policy`` and ``train consistency``.

Layout (``out/``)::

    config.json          the run's settings (a resume must match them)
    log.jsonl            loss rows and selection results (the training loop's)
    state/               resumable training state
    checkpoints/step_N/  EMA policy checkpoints kept by selection success (best ``keep_best``)
    evals/step_N.jsonl   per-episode results of the selection rollouts
    best/                the best checkpoint so far (a copy; loadable on its own)
    final/               the EMA policy at the last step

Checkpoint selection uses rollouts on seeds from ``SELECTION_SEED_START``, apart from test
seeds (``TEST_SEED_START``) and demonstration seeds, so picking the best checkpoints does not
peek at the test episodes. (The paper selects on its evaluation episodes; we do not.)
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from torch import nn

from sahorizon.evaluation.evaluate import SELECTION_SEED_START, EvalConfig, evaluate
from sahorizon.outputs import TRAINING, guard_output
from sahorizon.policies import save_policy
from sahorizon.progress import Progress
from sahorizon.training.distributed import barrier, is_main
from sahorizon.training.loop import LoopResult, TrainLoop
from sahorizon.training.state import recover_train_state

CONFIG_FILE = "config.json"


def open_run(out: Path, kind: str, config: Any, load: Callable[[dict[str, Any]], Any], resume: bool,
             overwrite: bool, inputs: tuple[str | Path, ...]) -> None:
    """Check ``out`` before a run starts or resumes: it holds nothing else (``guard_output``), a
    resume finds the same settings it was started with (``load`` reads the saved ones), a new
    run finds no state; a kill's half-done state swap is finished first. Under torchrun, rank 0
    checks while the others wait."""
    if is_main():
        _check_run(out, kind, config, load, resume, overwrite, inputs)
    barrier()


def _check_run(out: Path, kind: str, config: Any, load: Callable[[dict[str, Any]], Any], resume: bool,
               overwrite: bool, inputs: tuple[str | Path, ...]) -> None:
    guard_output(out, kind, overwrite=overwrite, also=(TRAINING,), inputs=inputs)
    recover_train_state(out / "state")
    cfg_path = out / CONFIG_FILE
    if resume:
        if not cfg_path.exists():
            raise FileNotFoundError(f"{cfg_path}: nothing to resume (no run in {out})")
        saved = load(json.loads(cfg_path.read_text()))
        if saved != config:
            now, then = config.to_dict(), saved.to_dict()
            diff = {k: (then.get(k), now.get(k)) for k in sorted(set(now) | set(then)) if then.get(k) != now.get(k)}
            raise ValueError(f"{cfg_path}: --resume with different settings {diff} (saved, given)")
    elif (out / "state").exists():
        raise FileExistsError(f"{out} already holds a run; pass --resume to continue it or choose a new --out")


def write_config(out: Path, config: Any) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / CONFIG_FILE).write_text(json.dumps(config.to_dict(), indent=1))


def copy_checkpoint(src: Path, dst: Path) -> None:
    tmp = dst.with_name(dst.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(src, tmp)
    shutil.rmtree(dst, ignore_errors=True)
    tmp.rename(dst)


def run_selected(loop: TrainLoop, config: Any, out: Path, task: str, exec_horizon: int, resume: bool,
                 progress: Progress | None) -> tuple[LoopResult, list[dict[str, Any]]]:
    """Run ``loop`` (resumed first with ``resume``) with :class:`Selection` every ``config.eval_every``
    steps; writes ``config.json`` on a new run, ``final/`` and ``best/`` at the end (rank 0 of a
    data-parallel run; the others return when it has). Returns the loop's result and the best
    checkpoints' rows."""
    selection = Selection(out, task, exec_horizon, config.eval_episodes, config.eval_workers, config.keep_best,
                          progress, loop.resume()["best"] if resume else None)
    if not resume and loop.main:
        write_config(out, config)
    result = loop.run(progress, evaluate=selection, state_info=lambda: {"best": selection.best, "task": task})
    if loop.main:
        selection.finish(loop.averaged)
    barrier()
    return result, selection.best


class Selection:
    """The loop's ``evaluate`` hook: save the averaged policy as ``checkpoints/step_N``, roll it out
    on the selection seeds, keep the ``keep_best`` best (ties: the later) and copy the best to ``best/``.

    ``best`` (``[{"step", "success_rate"}]``, best first) is saved with the training state, so a
    resumed run passes it back in."""

    def __init__(self, out: Path, task: str, exec_horizon: int, episodes: int, workers: int, keep_best: int,
                 progress: Progress | None, best: list[dict[str, Any]] | None = None) -> None:
        self.out, self.task, self.exec_horizon = out, task, exec_horizon
        self.episodes, self.workers, self.keep_best, self.progress = episodes, workers, keep_best, progress
        self.best: list[dict[str, Any]] = list(best or [])

    def __call__(self, at: int, train_loss: float, averaged: nn.Module) -> dict[str, Any]:
        ckpt = self.out / "checkpoints" / f"step_{at:06d}"
        save_policy(averaged, ckpt)
        ecfg = EvalConfig(ckpt, self.task, self.exec_horizon, episodes=self.episodes,
                          seed_start=SELECTION_SEED_START, workers=self.workers, threads=1)
        summary, _ = evaluate(ecfg, self.out / "evals" / f"step_{at:06d}.jsonl", self.progress)
        self.best.append({"step": at, "success_rate": summary.success_rate})
        self.best.sort(key=lambda r: (-r["success_rate"], -r["step"]))  # ties: the later, better-trained
        for dropped in self.best[self.keep_best:]:
            shutil.rmtree(self.out / "checkpoints" / f"step_{dropped['step']:06d}", ignore_errors=True)
        del self.best[self.keep_best:]
        copy_checkpoint(self.out / "checkpoints" / f"step_{self.best[0]['step']:06d}", self.out / "best")
        return {"step": at, "selection_success": summary.success_rate, "episodes": summary.episodes}

    def finish(self, averaged: nn.Module) -> None:
        """``final/`` is the averaged policy at the last step; without selection it is ``best/`` too."""
        save_policy(averaged, self.out / "final")
        if not self.best:
            copy_checkpoint(self.out / "final", self.out / "best")
