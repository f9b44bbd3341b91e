"""Issue F's data-loss cases, each on real files the project wrote: nothing overwritten, nothing mixed."""

from __future__ import annotations

import json
import shutil
import warnings

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from sahorizon.cli.main import app
from sahorizon.outputs import (DEMOS, FORECASTER, LABELS, POLICY, POLICY_RUN, TRAINING, OutputExistsError,
                               guard_output, kind_of)

runner = CliRunner()


def _digest(path):
    return {p.relative_to(path).as_posix(): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()} \
        if path.is_dir() else path.read_bytes()


def test_kinds_of_what_the_project_writes(lift_demos, tiny_sa_run, tmp_path):
    checkpoint, forecaster = tiny_sa_run
    assert kind_of(lift_demos) == DEMOS and kind_of(checkpoint) == POLICY and kind_of(forecaster) == FORECASTER
    assert kind_of(checkpoint.parent) == POLICY_RUN and kind_of(tmp_path / "nothing") is None
    (tmp_path / "empty").mkdir()
    assert kind_of(tmp_path / "empty") is None
    (tmp_path / "run" / "state").mkdir(parents=True)
    assert kind_of(tmp_path / "run") == TRAINING
    with pytest.raises(OutputExistsError, match=r"holds a demonstration file, not an SA label file.*--overwrite"):
        guard_output(lift_demos, LABELS)


def test_label_refuses_to_write_over_the_demonstrations(lift_demos, tmp_path):
    """Case 1: `attention label --out <the demo file>` used to replace the demos with labels."""
    data = tmp_path / "lift.hdf5"
    shutil.copy(lift_demos, data)
    before = data.read_bytes()
    for extra in ([], ["--overwrite"]):
        r = runner.invoke(app, ["attention", "label", "--data", str(data), "--scores", str(tmp_path / "scores"),
                                "--out", str(data), *extra])
        assert r.exit_code == 2 and "is also an input" in r.output, r.output
    other = tmp_path / "other.hdf5"
    shutil.copy(lift_demos, other)
    r = runner.invoke(app, ["attention", "label", "--data", str(data), "--scores", str(tmp_path / "scores"),
                            "--out", str(other)])
    assert r.exit_code == 2 and "holds a demonstration file" in r.output, r.output
    assert data.read_bytes() == before and other.read_bytes() == before


def test_trainers_refuse_a_folder_of_another_model(lift_demos, tiny_sa_run, tmp_path):
    """Case 2: train scores / forecaster onto a policy, train policy onto a policy checkpoint."""
    checkpoint, forecaster = tiny_sa_run
    policy = tmp_path / "policy"
    shutil.copytree(checkpoint, policy)
    before = _digest(policy)
    r = runner.invoke(app, ["train", "scores", "--data", str(lift_demos), "--out", str(policy), "--steps", "2",
                            "--threads", "1"])
    assert r.exit_code == 2 and "holds a policy checkpoint, not a score model" in r.output, r.output
    r = runner.invoke(app, ["train", "forecaster", "--data", str(lift_demos), "--out", str(policy), "--steps", "2"])
    assert r.exit_code == 2 and "holds a policy checkpoint, not a forecaster" in r.output, r.output
    r = runner.invoke(app, ["train", "policy", "--data", str(lift_demos), "--out", str(policy), "--steps", "3"])
    assert r.exit_code == 2 and "holds a policy checkpoint, not a policy training run" in r.output, r.output
    assert _digest(policy) == before
    r = runner.invoke(app, ["train", "forecaster", "--data", str(lift_demos), "--out", str(forecaster.parent / "policy"),
                            "--steps", "2"])
    assert r.exit_code == 2 and "holds a policy training run" in r.output


def test_overwrite_replaces_another_kind(lift_demos, tiny_sa_run, tmp_path):
    from sahorizon.attention.estimator import EstimatorConfig
    from sahorizon.training.scores import ScoreTrainConfig, train_scores

    checkpoint, _ = tiny_sa_run
    target = tmp_path / "was_a_policy"
    shutil.copytree(checkpoint, target)
    cfg = ScoreTrainConfig(str(lift_demos), str(target), estimator=EstimatorConfig(hidden=16, depth=1, steps=3,
                                                                                    batch_size=16, threads=1))
    train_scores(cfg, overwrite=True)
    assert kind_of(target) == "a score model"


def test_resume_with_nothing_to_resume_is_an_error(lift_demos, tmp_path):
    r = runner.invoke(app, ["train", "scores", "--data", str(lift_demos), "--out", str(tmp_path / "s"), "--resume"])
    assert r.exit_code == 2 and "nothing to resume" in r.output, r.output
    r = runner.invoke(app, ["train", "forecaster", "--data", str(lift_demos), "--out", str(tmp_path / "f"), "--resume"])
    assert r.exit_code == 2 and "nothing to resume" in r.output, r.output


def test_a_second_eval_into_the_same_rows_is_refused_and_duplicates_count_once(tiny_sa_run, tmp_path):
    """Case 3: two evals with one --out used to write every seed twice."""
    from sahorizon.evaluation.evaluate import EvalConfig, evaluate, read_results
    from sahorizon.evaluation.results import DuplicateRowsWarning, RowsBusyError, episode_log

    checkpoint, _ = tiny_sa_run
    out = tmp_path / "eval.jsonl"
    cfg = EvalConfig(checkpoint, "lift", 4, episodes=2, max_steps=16)
    with episode_log(tmp_path, "eval.jsonl").exclusive():  # another process is writing these rows
        with pytest.raises(RowsBusyError, match="another sahorizon process"):
            evaluate(cfg, out)
    summary, _ = evaluate(cfg, out)
    assert summary.episodes == 2 and not (tmp_path / "eval.jsonl.lock").exists()
    lines = out.read_text().splitlines()
    out.write_text("\n".join(lines + lines) + "\n")  # what two unlocked writers left behind
    with pytest.warns(DuplicateRowsWarning, match="2 duplicate rows"):
        rows = read_results(out, cfg.identity())
    assert len(rows) == 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DuplicateRowsWarning)
        assert evaluate(cfg, out)[0].episodes == 2


def _retrain(checkpoint):
    """Other weights in the same folder, as a retraining would leave them."""
    from safetensors.torch import load_file, save_file

    path = checkpoint / "model.safetensors"
    tensors = load_file(str(path))
    name = next(k for k in tensors if not k.startswith("normalizer."))
    tensors[name] = tensors[name] + 0.01
    save_file(tensors, str(path))


def test_eval_rows_of_other_weights_are_refused(tiny_sa_run, tmp_path):
    """Case 4 (eval): rows were recognised by the checkpoint's path, not its weights."""
    from sahorizon.evaluation.evaluate import EvalConfig, evaluate

    checkpoint = tmp_path / "ckpt"
    shutil.copytree(tiny_sa_run[0], checkpoint)
    out = tmp_path / "eval.jsonl"
    evaluate(EvalConfig(checkpoint, "lift", 4, episodes=1, max_steps=16), out)
    _retrain(checkpoint)
    with pytest.raises(ValueError, match="other weights in .*retrained"):
        evaluate(EvalConfig(checkpoint, "lift", 4, episodes=1, max_steps=16), out)
    summary, rows = evaluate(EvalConfig(checkpoint, "lift", 4, episodes=1, max_steps=16), out, overwrite=True)
    assert summary.episodes == 1 and len(out.read_text().splitlines()) == 1


def test_benchmark_rows_of_other_weights_are_refused(tiny_sa_run, tmp_path):
    """Case 4 (benchmark): after retraining into the same folder a re-run mixed old and new episodes."""
    from sahorizon.evaluation.benchmark import BenchmarkConfig, run_benchmark

    checkpoint = tmp_path / "ckpt"
    shutil.copytree(tiny_sa_run[0], checkpoint)
    cfg = BenchmarkConfig.from_dict({"out": str(tmp_path / "bench"), "target_avg_horizon": 4, "episodes": 1,
                                     "max_steps": 8, "rules": ["fixed"],
                                     "tasks": {"lift": {"checkpoints": [str(checkpoint)]}}})
    run_benchmark(cfg)
    rows = (tmp_path / "bench" / "results.jsonl").read_text()
    assert json.loads(rows)["spec"]["model_ids"]["checkpoint"]
    _retrain(checkpoint)
    with pytest.raises(ValueError, match="results.jsonl:1: made with other weights of its checkpoint"):
        run_benchmark(cfg)
    assert (tmp_path / "bench" / "results.jsonl").read_text() == rows
    with pytest.raises(OutputExistsError, match="holds a policy checkpoint"):
        run_benchmark(BenchmarkConfig.from_dict({**cfg.to_dict(), "out": str(checkpoint)}))


def _bad_copy(lift_demos, tmp_path, edit):
    path = tmp_path / "bad.hdf5"
    shutil.copy(lift_demos, path)
    with h5py.File(path, "a") as f:
        edit(f)
    return path


@pytest.mark.parametrize("case, edit, message", [
    ("no object", lambda f: f.__delitem__("data/demo_1/obs/object"), "data/demo_1/obs/object: missing"),
    ("nan", lambda f: f["data/demo_0/obs/robot0_eef_pos"].__setitem__((3, 1), np.nan),
     "data/demo_0/obs/robot0_eef_pos: has a non-finite value at step 3"),
    ("inf", lambda f: f["data/demo_2/obs/object"].__setitem__((0, 0), np.inf),
     "data/demo_2/obs/object: has a non-finite value at step 0"),
    ("can-labelled lift", lambda f: f["data"].attrs.__setitem__(
        "env_args", json.dumps({**json.loads(f["data"].attrs["env_args"]), "env_name": "PickPlaceCan"})),
     "data/demo_0/obs/object: has shape"),
])
def test_inspect_finds_what_training_refuses(lift_demos, tmp_path, case, edit, message):
    """Case 5: `inspect` reported these as valid (exit 0) although training refuses them."""
    path = _bad_copy(lift_demos, tmp_path, edit)
    r = runner.invoke(app, ["inspect", str(path)])
    assert r.exit_code == 2 and message in r.output and str(path) in r.output, r.output


def test_inspect_all_lists_every_problem_and_a_good_file_passes(lift_demos, tmp_path):
    def edit(f):
        del f["data/demo_1/obs/object"]
        f["data/demo_2/actions"][1, 0] = np.nan
        del f["mask/valid"]

    path = _bad_copy(lift_demos, tmp_path, edit)
    r = runner.invoke(app, ["inspect", str(path)])
    assert r.exit_code == 2 and "(2 more; --all lists them)" in r.output
    r = runner.invoke(app, ["inspect", str(path), "--all"])
    assert r.exit_code == 2
    assert all(m in r.output for m in ("demo_1/obs/object: missing", "demo_2/actions: has a non-finite value at step 1",
                                       "no valid split"))
    r = runner.invoke(app, ["inspect", str(lift_demos)])
    assert r.exit_code == 0 and "demos: 3" in r.output


def test_collect_refuses_foreign_outputs_without_a_traceback(lift_demos, tiny_sa_run, tmp_path):
    labels = tmp_path / "labels.hdf5"
    with h5py.File(labels, "w") as f:
        f.attrs["label_sigma"] = 0.02
    text = tmp_path / "notes.hdf5"
    text.write_text("not hdf5")
    for out, message in ((labels, "holds an SA label file, not a demonstration file"),
                         (text, "holds a file"), (tiny_sa_run[0], "holds a policy checkpoint")):
        r = runner.invoke(app, ["collect", "--task", "lift", "--episodes", "1", "--out", str(out)])
        assert r.exit_code == 2 and message in r.output and "Traceback" not in r.output, r.output
    r = runner.invoke(app, ["collect", "--task", "can", "--episodes", "1", "--out", str(lift_demos)])
    assert r.exit_code == 2 and "cannot append demos for 'PickPlaceCan'" in r.output, r.output


def test_a_failed_training_leaves_no_empty_folder(lift_demos, tmp_path):
    bad = _bad_copy(lift_demos, tmp_path, lambda f: f["data/demo_0/obs/object"].__setitem__((1, 1), np.nan))
    out = tmp_path / "scores"
    r = runner.invoke(app, ["train", "scores", "--data", str(bad), "--out", str(out), "--steps", "2"])
    assert r.exit_code == 2 and "data/demo_0/obs/object: has a non-finite value at step 1" in r.output, r.output
    assert not out.exists()


def test_collect_does_not_silently_redraw_an_existing_split(tmp_path):
    from sahorizon.data.hdf5 import split_settings

    out = tmp_path / "lift.hdf5"
    r = runner.invoke(app, ["collect", "--task", "lift", "--episodes", "2", "--out", str(out), "--valid-fraction", "0.5"])
    assert r.exit_code == 0, r.output
    assert split_settings(out) == (0.5, 0)
    before = out.read_bytes()
    r = runner.invoke(app, ["collect", "--task", "lift", "--episodes", "3", "--out", str(out)])
    assert r.exit_code == 2 and "drawn with --valid-fraction 0.5" in r.output, r.output
    assert out.read_bytes() == before


def test_train_policy_on_a_file_without_masks_says_so(lift_demos, tmp_path):
    path = _bad_copy(lift_demos, tmp_path, lambda f: f.__delitem__("mask"))
    r = runner.invoke(app, ["train", "policy", "--data", str(path), "--out", str(tmp_path / "run"), "--steps", "2"])
    assert r.exit_code == 2 and "no mask/train split to train on" in r.output and "Traceback" not in r.output, r.output
    assert not (tmp_path / "run").exists()  # and no empty run folder is left behind


def test_collect_into_a_file_another_process_holds_open(lift_demos, tmp_path):
    """A locked output (another writer has it open) is a one-line error, not a traceback."""
    import subprocess
    import sys

    path = tmp_path / "lift.hdf5"
    shutil.copy(lift_demos, path)
    holder = subprocess.Popen([sys.executable, "-c", "import h5py, sys, time; f = h5py.File(sys.argv[1], 'a'); "
                               "print('open', flush=True); time.sleep(60)", str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "open"
        r = runner.invoke(app, ["collect", "--task", "lift", "--episodes", "4", "--out", str(path),
                                "--valid-fraction", "0.34"])
        assert r.exit_code == 2 and "cannot be opened now (is another process writing it?)" in r.output, r.output
        assert "Traceback" not in r.output
    finally:
        holder.kill()
        holder.wait()
