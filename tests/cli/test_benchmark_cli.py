"""`sahorizon calibrate` and `sahorizon benchmark` through the CLI, on a real (tiny) Lift run."""

import json
import os
import signal
import subprocess
import sys
import time

import yaml
from typer.testing import CliRunner

from sahorizon.cli.main import app

runner = CliRunner()


def test_calibrate_writes_the_threshold_with_the_run(tiny_sa_run, tmp_path):
    checkpoint, forecaster = tiny_sa_run
    out = tmp_path / "cal.json"
    r = runner.invoke(app, ["calibrate", "--checkpoint", str(checkpoint), "--forecaster", str(forecaster),
                            "--task", "lift", "--target-avg-horizon", "4", "--episodes", "1",
                            "--disturbance", "jumping", "--max-steps", "48", "--out", str(out)])
    assert r.exit_code == 0, r.output
    record = json.loads(out.read_text())
    cal = record["calibration"]
    assert record["key"] == {"task": "lift", "disturbance": "jumping", "checkpoint": record["spec"]["checkpoint"],
                             "target_avg_horizon": 4, "rule": "sa", "coherence": "none"}
    assert record["schema"] == 1 and cal["seeds"] == [300000]
    assert cal["history"][0][0] == 1e12 and cal["c_att"] > 0
    assert record["spec"]["disturbance"]["kind"] == "jumping"
    assert f"C_att {cal['c_att']:.6g}" in r.output
    assert record["spec"]["max_steps"] == 48
    r = runner.invoke(app, ["calibrate", "--checkpoint", str(checkpoint), "--forecaster", str(forecaster),
                            "--task", "lift", "--max-steps", "0", "--out", str(tmp_path / "no.json")])
    assert r.exit_code == 2 and "max_steps must be >= 1, got 0" in r.output and not (tmp_path / "no.json").exists()


def test_benchmark_cli_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("out: x\ntasks: {lift: {checkpoints: [nowhere]}}\nrules: [fixed]\n")
    r = runner.invoke(app, ["benchmark", "--config", str(bad)])
    assert r.exit_code == 2 and "nowhere" in r.output
    r = runner.invoke(app, ["benchmark", "--config", str(tmp_path / "missing.yaml")])
    assert r.exit_code == 2 and "missing.yaml" in r.output
    r = runner.invoke(app, ["benchmark", "--config", str(bad), "--checkpoint", "elsewhere"])
    assert r.exit_code == 2 and "bad.yaml" in r.output and "['elsewhere'] are not in the config" in r.output
    # narrowed to a disturbance outside the headline's, the headline is narrowed with it (it was refused)
    headed = tmp_path / "headed.yaml"
    headed.write_text("out: x\ntasks: {lift: {checkpoints: [nowhere]}}\nrules: [fixed]\n"
                      "disturbances: {none: {kind: none}, moving: {kind: moving}}\n"
                      "headline: {episodes: 100, disturbances: [moving]}\n")
    r = runner.invoke(app, ["benchmark", "--config", str(headed), "--disturbance", "none"])
    assert r.exit_code == 2 and "headline" not in r.output and "nowhere" in r.output
    r = runner.invoke(app, ["benchmark", "--config", str(bad), "--rule", "sa"])
    assert r.exit_code == 2 and "bad.yaml: rules ['sa'] are not in the config (fixed)" in r.output
    assert "Traceback" not in r.output


def test_calibrate_stops_at_an_unreachable_target_and_exits_non_zero(tiny_sa_run, tmp_path):
    """T_H is 8: a mean T_a of 12 is out of reach; one probe tells, no bisection toward it."""
    checkpoint, forecaster = tiny_sa_run
    out = tmp_path / "cal.json"
    r = runner.invoke(app, ["calibrate", "--checkpoint", str(checkpoint), "--forecaster", str(forecaster),
                            "--task", "lift", "--target-avg-horizon", "12", "--episodes", "1", "--max-steps", "48",
                            "--out", str(out)])
    assert r.exit_code == 1 and "was not reached" in r.output, r.output
    cal = json.loads(out.read_text())["calibration"]
    assert not cal["converged"] and len(cal["history"]) == 1 and cal["history"][0][0] == 1e12


def test_a_sigterm_stops_a_background_benchmark_keeping_its_rows_and_freeing_its_lock(tiny_sa_run, tmp_path):
    """``kill PID`` of a benchmark started with ``&`` (SIGINT ignored) ends it as Ctrl-C does: the finished
    episodes stay, the lock goes, and the same command continues."""
    checkpoint, _ = tiny_sa_run
    out = tmp_path / "bench"
    config = tmp_path / "b.yaml"
    config.write_text(yaml.safe_dump({"out": str(out), "episodes": 12, "max_steps": 24, "rules": ["fixed"],
                                      "target_avg_horizon": 4, "workers": 1,
                                      "disturbances": {"none": {"kind": "none"}},
                                      "tasks": {"lift": {"checkpoints": [str(checkpoint)]}}}))
    command = [sys.executable, "-c", "from sahorizon.cli.main import main; main()", "benchmark", "--config", str(config)]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    results, lock = out / "results.jsonl", out / "results.jsonl.lock"
    deadline = time.monotonic() + 240
    while not (results.exists() and results.read_text().count("\n") >= 2) and proc.poll() is None:
        assert time.monotonic() < deadline, "no episode finished in 240 s"
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted; finished episodes are kept" in err and "Traceback" not in err
    assert not lock.exists()
    kept = [json.loads(line)["seed"] for line in results.read_text().splitlines() if line.strip()]
    assert 2 <= len(kept) < 12
    r = runner.invoke(app, ["benchmark", "--config", str(config)])
    assert r.exit_code == 0, r.output
    seeds = [json.loads(line)["seed"] for line in results.read_text().splitlines() if line.strip()]
    assert sorted(seeds) == list(range(100000, 100012)) and seeds[:len(kept)] == kept


def test_a_narrowed_run_saves_the_whole_sweep_beside_its_rows(tiny_sa_run, tmp_path):
    checkpoint, _ = tiny_sa_run
    config = tmp_path / "b.yaml"
    config.write_text(yaml.safe_dump({"out": str(tmp_path / "bench"), "episodes": 1, "max_steps": 8,
                                      "rules": ["fixed"], "target_avg_horizon": 4, "workers": 1,
                                      "disturbances": {"none": {"kind": "none"}, "jumping": {"kind": "jumping"}},
                                      "tasks": {"lift": {"checkpoints": [str(checkpoint)]}}}))
    r = runner.invoke(app, ["benchmark", "--config", str(config), "--disturbance", "none", "--episodes", "2"])
    assert r.exit_code == 0, r.output
    saved = yaml.safe_load((tmp_path / "bench" / "config.yaml").read_text())
    assert sorted(saved["disturbances"]) == ["jumping", "none"] and saved["episodes"] == 2
    rows = [json.loads(line) for line in (tmp_path / "bench" / "results.jsonl").read_text().splitlines()]
    assert {r["cell"]["disturbance"] for r in rows} == {"none"} and len(rows) == 2


def test_a_bad_backend_is_one_line_naming_it(tiny_sa_run):
    checkpoint, _ = tiny_sa_run
    r = runner.invoke(app, ["eval", "--checkpoint", str(checkpoint), "--task", "lift", "--exec-horizon", "4",
                            "--backend", "rai"])
    assert r.exit_code == 2 and "unknown backend 'rai'" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["eval", "--checkpoint", str(checkpoint), "--task", "lift", "--exec-horizon", "4",
                            "--backend", "local", "--address", "127.0.0.1:6379"])
    assert r.exit_code == 2 and "is for the ray backend" in r.output
