"""End-to-end smoke run through the CLI: collect 3 demos -> train 20 steps -> evaluate 1 episode."""

import json

from typer.testing import CliRunner

from sahorizon.cli.main import app

runner = CliRunner()


def test_collect_train_evaluate(tmp_path):
    data, run = tmp_path / "lift.hdf5", tmp_path / "run"
    r = runner.invoke(app, ["collect", "--task", "lift", "--episodes", "3", "--out", str(data)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["train", "policy", "--data", str(data), "--out", str(run), "--steps", "20",
                            "--batch-size", "8", "--pred-horizon", "16", "--down-dims", "16,32",
                            "--warmup-steps", "2", "--threads", "1"])
    assert r.exit_code == 0, r.output
    assert "20 steps" in r.output
    out = tmp_path / "eval.jsonl"
    r = runner.invoke(app, ["eval", "--checkpoint", str(run / "best"), "--task", "lift", "--exec-horizon", "8",
                            "--episodes", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(rows) == 1 and rows[0]["seed"] == 100000
    assert rows[0]["num_samplings"] == len(rows[0]["chunks"]) >= 1
    assert all(c["exec_horizon"] == 8 for c in rows[0]["chunks"])
    assert "success" in r.output and "ms/chunk" in r.output
    # a second run finds the episode done and does not repeat it
    r = runner.invoke(app, ["eval", "--checkpoint", str(run / "best"), "--task", "lift", "--exec-horizon", "8",
                            "--episodes", "1", "--out", str(out)])
    assert r.exit_code == 0 and len(out.read_text().splitlines()) == 1


def test_train_and_eval_help():
    for args in (["train", "policy", "--help"], ["eval", "--help"], ["train", "--help"]):
        r = runner.invoke(app, args)
        assert r.exit_code == 0 and "Usage" in r.output, args
