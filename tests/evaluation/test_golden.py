"""Episode outcomes that refactors must not change.

``tests/fixtures/golden_benchmark.json`` was written before issue E's reshaping, by running the
config below on the shipped Lift policy (``artifacts/lift_policy``) and a fixed, untrained
forecaster (``tests/fixtures/golden_forecaster``, T_H 32, d_model 16, made with
``torch.manual_seed(0)``): fixed, SA (calibrated) and random rules, undisturbed and with the
jumping cube, two test seeds of 60 steps. Success, length, every chunk's start step and T_a, and
each calibration's tries must come out the same.

Across processor types the policy's float32 outputs differ in their last bits (the golden run
was made on another machine; on this AMD EPYC with AVX2, C_att comes out 17.984752 instead of 17.984764). So C_att
is compared to a relative 1e-5, the T_a of every try exactly, and the fixed and SA episodes exactly.
The random rule's episodes are not compared: its draws are seeded by the chunk's bytes
(``rules.base.chunk_rng``), so the last bits pick other horizons on another processor.
"""

import json
from pathlib import Path

import pytest

from sahorizon.evaluation.benchmark import BenchmarkConfig, run_benchmark

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures"


def golden_config(out: Path) -> BenchmarkConfig:
    return BenchmarkConfig.from_dict({
        "out": str(out), "target_avg_horizon": 16, "episodes": 2, "max_steps": 60, "seed_start": 100000,
        "rules": ["fixed", "sa", "random"], "workers": 1, "threads": 1,
        "calibration": {"episodes": 2, "max_iterations": 3, "tolerance": 0.5},
        "disturbances": {"none": {"kind": "none"},
                         "jumping": {"kind": "jumping", "trigger_distance": 0.3, "magnitude": 0.06}},
        "tasks": {"lift": {"checkpoints": [str(ROOT / "artifacts" / "lift_policy")],
                           "forecaster": str(FIXTURES / "golden_forecaster")}}})


def outcomes(out: Path) -> dict:
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    cal = [json.loads(line) for line in (out / "calibration.jsonl").read_text().splitlines()]
    episodes = [{"disturbance": r["cell"]["disturbance"], "rule": r["cell"]["rule"], "horizon": r["cell"]["horizon"],
                 "seed": r["seed"], "success": r["success"], "length": r["length"],
                 "chunks": [[c["step"], c["exec_horizon"]] for c in r["chunks"]]} for r in rows]
    calibrations = [{"disturbance": c["key"]["disturbance"], "c_att": c["calibration"]["c_att"],
                     "history": [list(h) for h in c["calibration"]["history"]]} for c in cal]
    return {"episodes": sorted(episodes, key=lambda e: (e["disturbance"], e["rule"], e["seed"])),
            "calibrations": sorted(calibrations, key=lambda c: c["disturbance"])}


@pytest.fixture(scope="module")
def golden_run(tmp_path_factory) -> Path:
    """The golden config run once for this module's tests (each only reads its folder)."""
    return run_benchmark(golden_config(tmp_path_factory.mktemp("golden") / "bench"))


@pytest.mark.slow
def test_benchmark_outcomes_match_the_golden_run(golden_run):
    out = golden_run
    expected = json.loads((FIXTURES / "golden_benchmark.json").read_text())
    got = outcomes(out)
    for e, g in zip(expected["calibrations"], got["calibrations"], strict=True):
        assert g["disturbance"] == e["disturbance"] and g["c_att"] == pytest.approx(e["c_att"], rel=1e-5)
        assert [h[1] for h in g["history"]] == [h[1] for h in e["history"]]
        assert [h[0] for h in g["history"]] == pytest.approx([h[0] for h in e["history"]], rel=1e-5)
    for e, g in zip(expected["episodes"], got["episodes"], strict=True):
        assert (g["disturbance"], g["rule"], g["seed"]) == (e["disturbance"], e["rule"], e["seed"])
        if e["rule"] != "random":
            assert g == e, f"{e['disturbance']}/{e['rule']}/seed {e['seed']}"


@pytest.mark.slow
def test_report_rebuilds_the_table_from_the_rows_alone(golden_run, tmp_path):
    """`sahorizon report` on a copy of the rows (no config, no models) prints the benchmark's table."""
    import shutil

    from typer.testing import CliRunner

    from sahorizon.cli.main import app

    out = golden_run
    rows_only = tmp_path / "results" / "golden"
    rows_only.mkdir(parents=True)
    for name in ("results.jsonl", "calibration.jsonl"):
        shutil.copy(out / name, rows_only / name)
    r = CliRunner().invoke(app, ["report", str(rows_only)])
    assert r.exit_code == 0, r.output
    table = (out / "table.md").read_text()
    assert r.stdout == table.split("\n", 2)[2]  # the same, less the "# Benchmark <name>" heading
    assert (rows_only / "plots" / "pareto_lift.png").exists() and (rows_only / "table.md").exists()
    r = CliRunner().invoke(app, ["report", str(tmp_path / "nothing")])
    assert r.exit_code == 2 and "no results.jsonl rows" in r.output
