"""A kill at any instant of a state swap leaves a resumable state (issue F)."""

import json
import os
import shutil

import pytest
import torch

from sahorizon.training.state import load_train_state, recover_train_state, save_train_state


class Killed(BaseException):
    """Stands for SIGKILL at one instant: nothing after it runs."""


def _parts(step):
    torch.manual_seed(step)
    model, ema = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    model(torch.ones(1, 3)).sum().backward()
    opt.step()
    return model, ema, opt, torch.Generator().manual_seed(step)


def _save(directory, step):
    model, ema, opt, gen = _parts(step)
    save_train_state(directory, model, ema, opt, gen, {"step": step})


def _load(directory):
    model, ema, opt, gen = _parts(0)
    return load_train_state(directory, model, ema, opt, gen)["step"]


# The swap's steps: write the temporary state (tensors, then JSON), move the old state aside,
# move the new one in, delete the old one. A kill before step k has run leaves k - 1 of them done.
STEPS = ["save_file", "write_json", "replace_old", "replace_new", "rmtree_old"]


@pytest.mark.parametrize("kill_at", STEPS)
def test_a_kill_at_each_step_of_the_swap_leaves_a_resumable_state(tmp_path, monkeypatch, kill_at):
    import sahorizon.training.state as state

    directory = tmp_path / "state"
    _save(directory, 10)
    calls = {"replace": 0}
    real_replace, real_rmtree, real_save = os.replace, shutil.rmtree, state.save_file

    def save_file(*a, **k):
        if kill_at == "save_file":
            raise Killed
        return real_save(*a, **k)

    def replace(src, dst):
        calls["replace"] += 1
        if (kill_at, calls["replace"]) in (("replace_old", 1), ("replace_new", 2)):
            raise Killed
        return real_replace(src, dst)

    def rmtree(path, ignore_errors=False):
        if kill_at == "rmtree_old" and str(path).endswith(".old") and calls["replace"] == 2:
            raise Killed
        return real_rmtree(path, ignore_errors=ignore_errors)

    real_write_text = type(directory).write_text

    def write_text(self, text, *a, **k):
        if kill_at == "write_json" and self.name == "state.json":
            real_write_text(self, text[: len(text) // 2], *a, **k)  # killed halfway through the JSON
            raise Killed
        return real_write_text(self, text, *a, **k)

    monkeypatch.setattr(state, "save_file", save_file)
    monkeypatch.setattr(state.os, "replace", replace)
    monkeypatch.setattr(state.shutil, "rmtree", rmtree)
    monkeypatch.setattr(type(directory), "write_text", write_text)
    with pytest.raises(Killed):
        _save(directory, 20)
    monkeypatch.undo()
    # whatever instant the kill came at, a state is there to resume: the old one or the new one
    assert recover_train_state(directory)
    assert _load(directory) == (20 if kill_at in ("replace_new", "rmtree_old") else 10)
    assert not (tmp_path / "state.tmp").exists() and not (tmp_path / "state.old").exists()
    assert json.loads((directory / "state.json").read_text())["step"] in (10, 20)


def test_nothing_to_recover_is_said():
    from pathlib import Path

    assert not recover_train_state(Path("/nonexistent/state"))
