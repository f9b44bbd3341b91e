"""End-to-end through the CLI on real scripted demos: scores -> labels -> plot/diagnose -> forecaster
-> the SA rule driving the executor in a real Lift episode."""

import json

import h5py
import numpy as np
from typer.testing import CliRunner

from sahorizon.attention.forecaster import Forecaster
from sahorizon.attention.labels import read_labels
from sahorizon.cli.main import app
from sahorizon.data.hdf5 import DemoFile
from sahorizon.rules import SAHorizon

runner = CliRunner()


def test_scores_label_forecast(lift_demos, make_env, tmp_path):
    scores, fc = tmp_path / "scores", tmp_path / "forecaster"
    labels = tmp_path / "labels.sa.hdf5"
    r = runner.invoke(app, ["train", "scores", "--data", str(lift_demos), "--out", str(scores), "--steps", "30",
                            "--batch-size", "64", "--hidden", "32", "--depth", "1", "--threads", "1"])
    assert r.exit_code == 0, r.output
    assert "labels read at sigma" in r.output and "2 training demos, 1 held out" in r.output
    # the same --out again without --resume is refused, naming the folder
    r2 = runner.invoke(app, ["train", "scores", "--data", str(lift_demos), "--out", str(scores), "--steps", "30"])
    assert r2.exit_code == 2 and str(scores) in r2.output

    r = runner.invoke(app, ["train", "policy", "--data", str(lift_demos), "--out", str(tmp_path / "pol"),
                            "--steps", "5", "--batch-size", "8", "--down-dims", "16,32", "--warmup-steps", "1",
                            "--threads", "1"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["attention", "label", "--data", str(lift_demos), "--scores", str(scores),
                            "--out", str(tmp_path / "policy.sa.hdf5"), "--expectation", "policy",
                            "--policy", str(tmp_path / "pol" / "best"), "--n-samples", "2"])
    assert r.exit_code == 0, r.output
    with h5py.File(tmp_path / "policy.sa.hdf5") as h:
        assert h.attrs["expectation"] == "policy" and h.attrs["n_samples"] == 2
    r = runner.invoke(app, ["attention", "label", "--data", str(lift_demos), "--scores", str(scores), "--out", str(labels)])
    assert r.exit_code == 0, r.output
    with DemoFile(lift_demos) as f:
        lengths = f.lengths
    found = read_labels(labels)
    assert {k: len(v) for k, v in found.items()} == lengths
    assert all(np.all(np.isfinite(v)) and np.all(v >= 0) for v in found.values())
    with h5py.File(labels) as h:
        assert h.attrs["norm"] == "squared" and h.attrs["expectation"] == "dataset"

    r = runner.invoke(app, ["attention", "plot", "--data", str(lift_demos), "--labels", str(labels), "--demo", "1"])
    assert r.exit_code == 0, r.output
    png = tmp_path / "labels.sa_demo_1.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    r = runner.invoke(app, ["attention", "diagnose", "--data", str(lift_demos), "--scores", str(scores)])
    assert r.exit_code == 0, r.output
    assert "gain" in r.output and "robot0_eef_quat" in r.output and "grasp" in r.output
    r = runner.invoke(app, ["attention", "diagnose", "--data", str(lift_demos), "--scores", str(scores), "--truth"])
    assert r.exit_code == 0, r.output
    assert "Spearman (labels, truth)" in r.output and "median label/truth, contact" in r.output

    expert = tmp_path / "expert.sa.hdf5"
    r = runner.invoke(app, ["attention", "label", "--data", str(lift_demos), "--scores", str(scores),
                            "--source", "expert", "--out", str(expert)])
    assert r.exit_code == 0, r.output
    truth = read_labels(expert)
    assert {k: len(v) for k, v in truth.items()} == lengths
    for name, att in truth.items():
        with DemoFile(lift_demos) as f:
            closed = f.load(name).actions[:, -1] > 0
        first_close = int(np.argmax(closed))
        # the expert attends to the cube until it holds it, and is open loop afterwards
        assert att[first_close - 1] > att[1]
        assert np.all(att[first_close + 12:] == 0)

    r = runner.invoke(app, ["train", "forecaster", "--data", str(lift_demos), "--labels", str(labels),
                            "--out", str(fc), "--steps", "20", "--eval-every", "10", "--d-model", "16",
                            "--n-layers", "1", "--threads", "1"])
    assert r.exit_code == 0, r.output
    assert "Spearman" in r.output
    summary = json.loads((fc / "summary.json").read_text())
    assert summary["pred_horizon"] == 32 and np.isfinite(summary["valid_loss"])

    forecaster = Forecaster.load(fc)
    rule = SAHorizon(forecaster, c_att=float(np.median(found["demo_0"])) ** 0.5 * 8)
    from sahorizon.evaluation.rollout import rollout
    from sahorizon.policies import load_policy

    policy = load_policy(tmp_path / "pol" / "best")
    result = rollout(make_env("lift"), policy, rule, seed=100000, max_steps=40)
    assert result.length == 40
    assert all(1 <= c.exec_horizon <= 32 and len(c.info["forecast"]) == 32 for c in result.chunks)
    assert sum(c.exec_horizon for c in result.chunks[:-1]) < 40 <= sum(c.exec_horizon for c in result.chunks)
