"""Resumable training state as safetensors + JSON (no pickle), written atomically.

Tensors: the model's and the EMA model's weights, the optimizer's per-parameter tensors and
the data/noise generator's state. JSON: step, optimizer scalars, the run's history.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

STATE_TENSORS, STATE_JSON = "state.safetensors", "state.json"


def _flatten_optimizer(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    sd = opt.state_dict()
    tensors, scalars = {}, {}
    for idx, slot in sd["state"].items():
        for name, value in slot.items():
            if isinstance(value, torch.Tensor):
                tensors[f"optim.{idx}.{name}"] = value.detach().clone().contiguous()
            else:
                scalars[f"{idx}.{name}"] = value
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def _restore_optimizer(opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        if key.startswith("optim."):
            _, idx, name = key.split(".", 2)
            state.setdefault(int(idx), {})[name] = value
    for key, value in meta["scalars"].items():
        idx, name = key.split(".", 1)
        state.setdefault(int(idx), {})[name] = value
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})


def save_train_state(directory: Path, model: torch.nn.Module, ema_model: torch.nn.Module,
                     opt: torch.optim.Optimizer, generator: torch.Generator, info: dict[str, Any]) -> None:
    """Write to ``directory`` via a temporary sibling and a rename, so a kill never leaves half."""
    directory = Path(directory)
    tmp = directory.with_name(directory.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    tensors = {f"model.{k}": v.detach().clone().contiguous() for k, v in model.state_dict().items()}
    tensors |= {f"ema.{k}": v.detach().clone().contiguous() for k, v in ema_model.state_dict().items()}
    opt_tensors, opt_meta = _flatten_optimizer(opt)
    tensors |= opt_tensors
    tensors["generator"] = generator.get_state()
    save_file(tensors, str(tmp / STATE_TENSORS))
    (tmp / STATE_JSON).write_text(json.dumps({"optimizer": opt_meta, **info}, indent=1))
    old = directory.with_name(directory.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if directory.exists():
        os.replace(directory, old)
    os.replace(tmp, directory)
    shutil.rmtree(old, ignore_errors=True)


def _complete(directory: Path) -> bool:
    """Both files written (the JSON goes last, so its presence means the tensors are whole)."""
    if not (directory / STATE_TENSORS).is_file() or not (directory / STATE_JSON).is_file():
        return False
    try:
        json.loads((directory / STATE_JSON).read_text())
    except ValueError:
        return False
    return True


def recover_train_state(directory: Path) -> bool:
    """Finish a swap that a kill interrupted (see :func:`save_train_state`); True if a state is there.

    The swap is: write ``<dir>.tmp``, move ``<dir>`` to ``<dir>.old``, move ``<dir>.tmp`` to
    ``<dir>``, delete ``<dir>.old``. Killed after the first move, ``<dir>`` is missing: the newer
    ``.tmp`` is taken if it is complete, else ``.old``. Killed before or after, ``<dir>`` stands and
    the leftovers are removed.
    """
    directory = Path(directory)
    tmp, old = directory.with_name(directory.name + ".tmp"), directory.with_name(directory.name + ".old")
    if not directory.exists():
        for candidate in (tmp, old):
            if candidate.is_dir() and _complete(candidate):
                os.replace(candidate, directory)
                break
    if directory.exists():
        for leftover in (tmp, old):
            shutil.rmtree(leftover, ignore_errors=True)
    return directory.exists() and _complete(directory)


def load_train_state(directory: Path, model: torch.nn.Module, ema_model: torch.nn.Module,
                     opt: torch.optim.Optimizer, generator: torch.Generator) -> dict[str, Any]:
    """Restore everything :func:`save_train_state` wrote; returns its ``info`` (step, history).
    A swap a kill interrupted is finished first (:func:`recover_train_state`)."""
    directory = Path(directory)
    recover_train_state(directory)
    for name in (STATE_TENSORS, STATE_JSON):
        if not (directory / name).exists():
            raise FileNotFoundError(f"{directory / name}: no training state to resume from")
    tensors = load_file(str(directory / STATE_TENSORS))
    info = json.loads((directory / STATE_JSON).read_text())
    model.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")})
    ema_model.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("ema.")})
    _restore_optimizer(opt, tensors, info.pop("optimizer"))
    generator.set_state(tensors["generator"])
    return info


def open_model_state(out: Path, kind: str, data: str | Path, resume: bool, overwrite: bool) -> Path:
    """The ``state/`` folder of a single-model run in ``out`` (a forecaster, a frame VAE) after the checks
    every such run makes: ``out`` holds nothing of another kind (``outputs.guard_output``; ``data``, the
    input, is never written over), a kill's half-done state swap is finished, a new run finds no state
    and ``resume`` finds one. Raises the error that says which. Under torchrun, rank 0 checks while
    the others wait."""
    from sahorizon.outputs import TRAINING, guard_output
    from sahorizon.training.distributed import barrier, is_main

    state = out / "state"
    if is_main():
        guard_output(out, kind, overwrite=overwrite, also=(TRAINING,), inputs=(data,))
        recover_train_state(state)
        if state.exists() and not resume:
            raise FileExistsError(f"{out} already holds a training state; pass --resume to continue it or choose "
                                  f"another --out")
        if resume and not (state / STATE_JSON).exists():
            raise FileNotFoundError(f"{state}: nothing to resume (no training state in {out}); drop --resume to start")
    barrier()
    return state
