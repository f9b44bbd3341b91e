"""The benchmark runner in closed loop on real Lift episodes (tiny policy, short episodes):
calibrate, run every cell, resume without duplicating episodes, write tables and plots."""

import json
from dataclasses import dataclass

import numpy as np
import pytest

from sahorizon.evaluation.benchmark import BenchmarkConfig, cells, episode_specs, run_benchmark
from sahorizon.rules import HorizonDecision, RuleSpec


def _config(tmp_path, checkpoint, forecaster, **extra):
    data = {"out": str(tmp_path / "bench"), "target_avg_horizon": 4, "episodes": 2, "max_steps": 24,
            "rules": ["fixed", "sa", "random"], "workers": 1,
            "calibration": {"episodes": 1, "max_iterations": 5, "tolerance": 0.5},
            "pareto": {"exec_horizons": [2]},
            "disturbances": {"none": {"kind": "none"}, "jumping": {"kind": "jumping", "trigger_distance": 0.3}},
            "tasks": {"lift": {"checkpoints": [str(checkpoint)], "forecaster": str(forecaster)}}, **extra}
    return BenchmarkConfig.from_dict(data)


def test_benchmark_runs_resumes_and_reports(tiny_sa_run, tmp_path):
    checkpoint, forecaster = tiny_sa_run
    cfg = _config(tmp_path, checkpoint, forecaster)
    assert len(cells(cfg)) == 2 * 4  # 2 disturbances x (fixed 4, sa 4, random 4, fixed 2)
    out = run_benchmark(cfg)
    results = out / "results.jsonl"
    rows = [json.loads(line) for line in results.read_text().splitlines()]
    assert len(rows) == 8 * 2
    keys = {(json.dumps(r["cell"], sort_keys=True), r["seed"]) for r in rows}
    assert len(keys) == len(rows)
    cal = [json.loads(line) for line in (out / "calibration.jsonl").read_text().splitlines()]
    assert len(cal) == 2 and all(c["calibration"]["seeds"] == [300000] for c in cal)
    for r in rows:
        assert r["seed"] in (100000, 100001) and r["length"] <= 24
        if r["cell"]["rule"] == "fixed":
            assert {c["exec_horizon"] for c in r["chunks"]} == {r["cell"]["horizon"]}
        if r["cell"]["disturbance"] == "jumping":
            assert r["meta"]["disturbance"]["kind"] == "jumping" and r["meta"]["disturbance"]["moved_steps"] == 1
        if r["cell"]["rule"] == "random":
            c = next(c for c in cal if c["key"]["disturbance"] == r["cell"]["disturbance"])
            assert {ch["exec_horizon"] for ch in r["chunks"]} <= set(c["calibration"]["horizons"])
    sa = [r for r in rows if r["cell"]["rule"] == "sa"]
    assert all(len(c["info"]["forecast"]) == 8 for r in sa for c in r["chunks"])
    table = (out / "table.md").read_text()
    assert "| lift | jumping | sa | 4 |" in table and "rule − fixed" in table
    assert "calibration seeds 300000–300000 (global protocol)" in table
    assert all(r["episode_seconds"] > 0 for r in rows) and "core-hours for the 16 timed episodes." in table
    assert (out / "table.csv").read_text().count("\n") == 1 + 8
    for name in ("sa_episode_lift_jumping.png", "horizons_lift_none.png", "pareto_lift.png"):
        assert (out / "plots" / name).read_bytes()[:4] == b"\x89PNG"

    # resume: nothing is re-run; a line cut off by an interrupt is re-run once
    before = results.read_text()
    run_benchmark(cfg)
    assert results.read_text() == before
    lines = before.splitlines()
    results.write_text("\n".join(lines[:-1]) + "\n" + lines[-1][: len(lines[-1]) // 2])
    run_benchmark(cfg)
    rows = [json.loads(line) for line in results.read_text().splitlines() if line.endswith("}")]
    assert len({(json.dumps(r["cell"], sort_keys=True), r["seed"]) for r in rows}) == len(rows) == 16


def test_fixed_only_sweep_needs_no_forecaster_and_calibrates_nothing(tiny_sa_run, tmp_path):
    checkpoint, _ = tiny_sa_run
    cfg = BenchmarkConfig.from_dict({"out": str(tmp_path / "bench"), "target_avg_horizon": 8, "episodes": 1,
                                     "max_steps": 16, "rules": ["fixed"],
                                     "tasks": {"lift": {"checkpoints": [str(checkpoint)]}}})
    out = run_benchmark(cfg)
    (row,) = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert row["cell"]["horizon"] == 8 and {c["exec_horizon"] for c in row["chunks"]} == {8}
    assert not (out / "calibration.jsonl").exists() or not (out / "calibration.jsonl").read_text()
    table = (out / "table.md").read_text()
    assert "test seeds 100000–100000; " in table and "core-hours for the 1 timed episodes." in table
    assert "calibration" not in table


def test_config_errors_name_the_problem(tiny_sa_run, tmp_path):
    checkpoint, forecaster = tiny_sa_run
    with pytest.raises(ValueError, match="unknown benchmark settings"):
        _config(tmp_path, checkpoint, forecaster, episods=3)
    with pytest.raises(ValueError, match="overlap"):
        _config(tmp_path, checkpoint, forecaster, seed_start=300000)
    with pytest.raises(ValueError, match="sa rule needs a forecaster"):
        BenchmarkConfig.from_dict({"out": "x", "tasks": {"lift": {"checkpoints": ["c"]}}})
    with pytest.raises(KeyError, match="did you mean"):
        BenchmarkConfig.from_dict({"out": "x", "rules": ["fixed"], "tasks": {"lfit": {"checkpoints": ["c"]}}})
    with pytest.raises(ValueError, match="did you mean 'random'"):
        BenchmarkConfig.from_dict({"out": "x", "rules": ["fixed", "randon"], "tasks": {"lift": {"checkpoints": ["c"]}}})
    with pytest.raises(ValueError, match="list of rule names"):
        BenchmarkConfig.from_dict({"out": "x", "rules": "fixed", "tasks": {"lift": {"checkpoints": ["c"]}}})


def test_only_restricts_tasks_checkpoints_and_disturbances():
    cfg = BenchmarkConfig.from_dict({"out": "x", "rules": ["fixed"], "tasks": {
        "lift": {"checkpoints": ["l0", "l1"]}, "can": {"checkpoints": ["c0", "c1"]}},
        "disturbances": {"none": {"kind": "none"}, "moving": {"kind": "moving"}}})
    assert list(cfg.only(disturbances=["moving"]).disturbances) == ["moving"]
    assert cfg.only(disturbances=["moving"]).tasks == cfg.tasks
    assert {c.disturbance for c in cells(cfg.only(tasks=["lift"], disturbances=["none"]))} == {"none"}
    with pytest.raises(ValueError, match=r"disturbances \['jumping'\] are not in the config \(none, moving\)"):
        cfg.only(disturbances=["jumping"])
    assert {t: e.checkpoints for t, e in cfg.only(checkpoints=["c1"]).tasks.items()} == {"can": ("c1",)}
    assert {t: e.checkpoints for t, e in cfg.only(tasks=["lift"]).tasks.items()} == {"lift": ("l0", "l1")}
    assert cfg.only(checkpoints=["l1", "c0"]).tasks.keys() == {"lift", "can"}
    with pytest.raises(ValueError, match=r"checkpoints \['c2'\] are not in the config"):
        cfg.only(checkpoints=["c2"])
    with pytest.raises(ValueError, match=r"tasks \['square'\]"):
        cfg.only(tasks=["square"])
    with pytest.raises(ValueError, match="no checkpoint"):
        cfg.only(tasks=["lift"], checkpoints=["c0"])


def test_only_restricts_rules_with_their_options_and_pareto_cells():
    cfg = BenchmarkConfig.from_dict({"out": "x", "rules": ["fixed", "dvac", "oracle", "sa", "random"],
                                     "rule_options": {"dvac": {"samples": 4}, "oracle": {"far": 24}},
                                     "pareto": {"exec_horizons": [4, 8]},
                                     "tasks": {"lift": {"checkpoints": ["l0"], "forecaster": "f"}}})
    fixed = cfg.only(rules=["fixed"])
    assert fixed.rules == ("fixed",) and fixed.rule_options == {}
    assert sorted((c.rule, c.horizon) for c in cells(fixed)) == [("fixed", 4), ("fixed", 8), ("fixed", 16)]
    dvac = cfg.only(rules=["dvac", "oracle"])
    assert dvac.rule_options == {"dvac": {"samples": 4}, "oracle": {"far": 24}} and dvac.pareto_exec_horizons == ()
    assert sorted(c.rule for c in cells(dvac)) == ["dvac", "oracle"]
    assert dvac.cell_rule("lift", "dvac", 16).samples == 4
    assert [c.rule for c in cells(cfg.only(rules=["sa", "random"]))] == ["sa", "random"]
    with pytest.raises(ValueError, match=r"rule 'random' copies the horizons of 'sa': name 'sa' too"):
        cfg.only(rules=["random"])
    with pytest.raises(ValueError, match=r"rules \['near_far'\] are not in the config"):
        cfg.only(rules=["near_far"])


def test_only_keeps_the_headline_of_the_disturbances_it_keeps():
    cfg = BenchmarkConfig.from_dict({"out": "x", "rules": ["fixed"], "episodes": 10,
                                     "headline": {"episodes": 30, "disturbances": ["moving", "jumping"]},
                                     "tasks": {"lift": {"checkpoints": ["l0"]}},
                                     "disturbances": {"none": {"kind": "none"}, "moving": {"kind": "moving"},
                                                      "jumping": {"kind": "jumping"}}})
    jumping = cfg.only(disturbances=["jumping"])
    assert jumping.headline_disturbances == ("jumping",)
    assert [len(jumping.cell_seeds(c)) for c in cells(jumping)] == [30]
    assert cfg.only(disturbances=["none"]).headline_disturbances == ()


def test_every_cell_gets_its_base_seeds_before_the_headline_extras():
    cfg = BenchmarkConfig.from_dict({"out": "x", "rules": ["fixed"], "episodes": 2, "seed_start": 10,
                                     "pareto": {"exec_horizons": [4]},
                                     "headline": {"episodes": 4, "disturbances": ["moving"]},
                                     "tasks": {"lift": {"checkpoints": ["l0", "l1"]}},
                                     "disturbances": {"moving": {"kind": "moving"}}})
    order = [(cell.checkpoint, cell.horizon, spec.seed) for cell, spec in episode_specs(cfg, {})]
    assert sorted(order[:8]) == sorted((c, h, s) for c in ("l0", "l1") for h in (4, 16) for s in (10, 11))
    assert order[8:] == [("l0", 16, 12), ("l1", 16, 12), ("l0", 16, 13), ("l1", 16, 13)]  # seed by seed


def test_missing_inputs_are_named_before_any_work(tiny_sa_run, tmp_path):
    checkpoint, _ = tiny_sa_run
    cfg = _config(tmp_path, checkpoint, tmp_path / "no_forecaster")
    with pytest.raises(FileNotFoundError, match="no_forecaster"):
        run_benchmark(cfg)
    assert not (tmp_path / "bench" / "results.jsonl").exists()


def test_per_episode_protocol_labels_its_rows(tiny_sa_run, tmp_path):
    checkpoint, forecaster = tiny_sa_run
    cfg = _config(tmp_path, checkpoint, forecaster, protocol="per-episode", rules=["sa"], episodes=1,
                  disturbances={"none": {"kind": "none"}}, pareto={})
    out = run_benchmark(cfg)
    (row,) = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert row["protocol"] == "per-episode" and row["cell"]["protocol"] == "per-episode"
    assert row["calibration"]["history"][0][0] == 1e12  # the T_a = T_H probe came first
    assert "sa (per-episode)" in (out / "table.md").read_text()


@dataclass(frozen=True)
class NearHorizon:
    """A new rule for the test: execute while the chunk's position stays within ``radius`` of a_t."""

    radius: float
    needs_trace = False

    def decide(self, chunk, obs_history, trace=None):
        far = np.flatnonzero(np.linalg.norm(chunk[:, :3] - chunk[0, :3], axis=1) > self.radius)
        return HorizonDecision(int(far[0]) if far.size else len(chunk), {"radius": self.radius})


@dataclass(frozen=True)
class NearSpec(RuleSpec):
    name = "near"
    calibration = "threshold"
    radius: float = 0.01

    def build(self, seed=0):
        return NearHorizon(self.radius)

    @classmethod
    def for_cell(cls, horizon, options):
        return cls(float(options.get("radius", 0.01)))

    @property
    def threshold(self):
        return self.radius

    def with_threshold(self, value):
        return NearSpec(float(value))


def test_a_new_rule_is_one_class_and_one_mapping_entry(tiny_sa_run, tmp_path, monkeypatch):
    """The benchmark calibrates and runs a rule it has never heard of, from the mapping alone."""
    from sahorizon import rules

    checkpoint, _ = tiny_sa_run
    monkeypatch.setitem(rules.RULES, "near", NearSpec)
    cfg = BenchmarkConfig.from_dict({
        "out": str(tmp_path / "bench"), "target_avg_horizon": 4, "episodes": 2, "max_steps": 24,
        "rules": ["fixed", "near"], "rule_options": {"near": {"radius": 0.02}},
        "calibration": {"episodes": 1, "max_iterations": 6, "tolerance": 1.5},
        "tasks": {"lift": {"checkpoints": [str(checkpoint)]}}})
    out = run_benchmark(cfg)
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert sorted(r["cell"]["rule"] for r in rows) == ["fixed", "fixed", "near", "near"]
    (cal,) = [json.loads(line) for line in (out / "calibration.jsonl").read_text().splitlines()]
    assert cal["key"]["rule"] == "near" and cal["calibration"]["history"][0][0] == 1e12
    near = [r for r in rows if r["cell"]["rule"] == "near"]
    assert all(r["spec"]["rule"] == {"name": "near", "radius": cal["calibration"]["c_att"]} for r in near)
    assert all(c["info"] == {"radius": cal["calibration"]["c_att"]} for r in near for c in r["chunks"])
    assert "| lift | none | near | 4 |" in (out / "table.md").read_text()


@pytest.mark.parametrize("extra, message", [
    ({"episodes": "ten"}, "episodes: expected a whole number, got 'ten'"),
    ({"rules": "fixed"}, "rules must be a list of rule names"),
    ({"tasks": {"lift": {"checkpoints": "runs/p/best"}}}, "tasks.lift.checkpoints: expected a list (each a string), got 'runs/p/best'"),
    ({"tasks": {"lift": {"checkpoints": ["c"], "forcaster": "f"}}}, "tasks.lift.forcaster: unknown setting (did you mean 'forecaster'?)"),
    ({"calibration": {"episodes": 2.5}}, "calibration.episodes: expected a whole number"),
    ({"calibration": {"episods": 2}}, "calibration.episods: unknown setting (did you mean 'episodes'?)"),
    ({"disturbances": {"m": {"kind": "moving", "speed": "fast"}}}, "disturbances.m.speed: expected a number"),
    ({"pareto": {"exec_horizons": [4, "8"]}}, "pareto.exec_horizons: expected a list of whole numbers"),
    ({"max_steps": True}, "max_steps: expected a whole number or nothing (null), got True"),
    ({"rule_options": {"fixed": {"horizon": 4}}}, "rule_options.fixed.horizon: unknown setting"),
    ({"backend": "rya"}, "unknown backend 'rya' (did you mean 'ray'?)"),
    ({"backend": {"kind": "ray", "adress": "h:1"}}, "backend: expected local, ray or {kind: ray, address: HOST:PORT}"),
])
def test_yaml_values_of_the_wrong_type_are_named(extra, message):
    data = {"out": "x", "rules": ["fixed"], "tasks": {"lift": {"checkpoints": ["c"]}}, **extra}
    with pytest.raises(ValueError) as err:
        BenchmarkConfig.from_dict(data)
    assert message in str(err.value)


def test_config_paths_resolve_against_the_config_file(tmp_path, monkeypatch):
    (tmp_path / "configs").mkdir()
    (tmp_path / "elsewhere").mkdir()
    config = tmp_path / "configs" / "b.yaml"
    config.write_text("out: ../results/b\nrules: [fixed, sa]\nrule_options: {sa: {vae: ../runs/v, gamma: 0.5}}\n"
                      "tasks: {lift: {checkpoints: [../runs/p/best], forecaster: ../runs/f}}\n")
    monkeypatch.chdir(tmp_path)
    cfg = BenchmarkConfig.from_yaml(config)
    assert cfg.out == "results/b" and cfg.tasks["lift"].checkpoints == ("runs/p/best",)
    assert cfg.tasks["lift"].forecaster == "runs/f"
    assert cfg.rule_options["sa"] == {"vae": "runs/v", "gamma": 0.5}  # a model folder, like the forecaster
    assert cfg.to_dict(relative_to="results/b")["rule_options"]["sa"]["vae"] == "../../runs/v"
    assert cfg.only(checkpoints=["runs/p/best"]).tasks["lift"].checkpoints == ("runs/p/best",)
    monkeypatch.chdir(tmp_path / "elsewhere")  # the same file means the same folders from anywhere
    cfg = BenchmarkConfig.from_yaml(config)
    assert cfg.out == str(tmp_path / "results" / "b") and cfg.tasks["lift"].forecaster == str(tmp_path / "runs" / "f")


def test_the_config_beside_the_rows_reads_back_as_the_same_sweep(tmp_path, monkeypatch):
    import yaml

    monkeypatch.chdir(tmp_path)
    cfg = BenchmarkConfig.from_dict({"out": "results/b", "rules": ["fixed", "sa"], "rule_options": {"sa": {"vae": "runs/v"}},
                                     "backend": {"kind": "ray", "address": "127.0.0.1:6379"},
                                     "tasks": {"lift": {"checkpoints": ["runs/p"], "forecaster": "runs/f"}}})
    (tmp_path / "results" / "b").mkdir(parents=True)
    saved = tmp_path / "results" / "b" / "config.yaml"
    saved.write_text(yaml.safe_dump(cfg.to_dict(relative_to="results/b")))
    assert BenchmarkConfig.from_yaml(saved) == cfg


def test_the_denoising_variance_rule_runs_from_the_sampling_trace(tiny_sa_run, tmp_path):
    """dvac reads what the sampler saw (predict_chunk(trace=True)) and is calibrated like SA."""
    checkpoint, _ = tiny_sa_run
    cfg = BenchmarkConfig.from_dict({
        "out": str(tmp_path / "bench"), "target_avg_horizon": 4, "episodes": 1, "max_steps": 16,
        "rules": ["fixed", "dvac"], "calibration": {"episodes": 1, "max_iterations": 4, "tolerance": 1.5},
        "tasks": {"lift": {"checkpoints": [str(checkpoint)]}}})
    out = run_benchmark(cfg)
    (cal,) = [json.loads(line) for line in (out / "calibration.jsonl").read_text().splitlines()]
    assert cal["key"]["rule"] == "dvac" and cal["calibration"]["history"][0][0] == 1e12
    (row,) = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()
              if json.loads(line)["cell"]["rule"] == "dvac"]
    assert all(len(c["info"]["variance"]) == 8 for c in row["chunks"])
    assert row["spec"]["rule"]["threshold"] == cal["calibration"]["c_att"]


def test_coherence_options_are_cells_of_their_own_and_the_oracle_is_calibrated(tiny_sa_run, tmp_path):
    """``coherence`` crosses every cell (own rows, own calibration, a label in the tables); the oracle
    reads the object's distance from the observation and is calibrated like every threshold rule."""
    checkpoint, _ = tiny_sa_run
    cfg = BenchmarkConfig.from_dict({
        "out": str(tmp_path / "bench"), "target_avg_horizon": 4, "episodes": 1, "max_steps": 16,
        "rules": ["fixed", "oracle"], "rule_options": {"oracle": {"radius": 0.5, "open_only": False}},
        "calibration": {"episodes": 1, "max_iterations": 4, "tolerance": 1.5},
        "coherence": {"none": {"mode": "none"}, "tied": {"mode": "inpaint", "steps": 2}},
        "tasks": {"lift": {"checkpoints": [str(checkpoint)]}}})
    assert [(c.rule, c.coherence) for c in cells(cfg)] == [("fixed", "none"), ("oracle", "none"),
                                                           ("fixed", "tied"), ("oracle", "tied")]
    out = run_benchmark(cfg)
    cals = [json.loads(line) for line in (out / "calibration.jsonl").read_text().splitlines()]
    assert sorted(c["key"]["coherence"] for c in cals) == ["none", "tied"] and all(c["key"]["rule"] == "oracle" for c in cals)
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    tied = [r for r in rows if r["cell"]["coherence"] == "tied"]
    assert len(tied) == 2 and all(r["spec"]["coherence"]["mode"] == "inpaint" for r in tied)
    assert all("coherence" not in r["spec"] for r in rows if r["cell"]["coherence"] == "none")
    assert all(c["jump"] < 1e-4 for r in tied for c in r["chunks"][1:])  # tied to the end: no jump
    oracle = [r for r in rows if r["cell"]["rule"] == "oracle"]
    assert all("distance" in c["info"] for r in oracle for c in r["chunks"])
    table = (out / "table.md").read_text()
    assert "| lift | none | oracle + tied | 4 |" in table and "How consecutive chunks disagree" in table
    with pytest.raises(ValueError, match="coherence.bad: coherence mode must be one of"):
        BenchmarkConfig.from_dict({"out": "x", "rules": ["fixed"], "coherence": {"bad": {"mode": "blend"}},
                                   "tasks": {"lift": {"checkpoints": ["c"]}}})


def test_a_rule_variant_has_its_own_settings_models_and_calibration(tiny_sa_run, tmp_path):
    """``sa:policy`` is the sa rule with its own forecaster (tasks.<t>.forecasters) and ``dvac:wide``
    the dvac rule with its own rule_options; each is a cell and a calibration of its own."""
    checkpoint, forecaster = tiny_sa_run
    cfg = BenchmarkConfig.from_dict({
        "out": str(tmp_path / "bench"), "target_avg_horizon": 4, "episodes": 1, "max_steps": 16,
        "rules": ["fixed", "dvac", "dvac:wide", "sa:policy"], "rule_options": {"dvac:wide": {"window": 6}},
        "calibration": {"episodes": 1, "max_iterations": 3, "tolerance": 1.5},
        "tasks": {"lift": {"checkpoints": [str(checkpoint)], "forecaster": "nowhere",
                           "forecasters": {"sa:policy": str(forecaster)}}}})
    assert cfg.cell_rule("lift", "dvac:wide", 4).window == 6 and cfg.cell_rule("lift", "dvac", 4).window == 4
    assert cfg.cell_rule("lift", "sa:policy", 4).forecaster == str(forecaster)
    out = run_benchmark(cfg)
    cals = [json.loads(line)["key"]["rule"] for line in (out / "calibration.jsonl").read_text().splitlines()]
    assert sorted(cals) == ["dvac", "dvac:wide", "sa:policy"]
    assert "| lift | none | dvac:wide | 4 |" in (out / "table.md").read_text()
    with pytest.raises(ValueError, match="unknown rule 'sx:policy'"):
        BenchmarkConfig.from_dict({"out": "x", "rules": ["fixed", "sx:policy"], "tasks": {"lift": {"checkpoints": ["c"]}}})


def test_recalibrating_on_more_seeds_supersedes_the_old_rows_without_overwriting(tiny_sa_run, tmp_path):
    """``calibration.confirm_episodes`` raised after a run: each calibration is redone on the longer seed
    list (starting at its old threshold, whose episodes are pooled, not rerun), appended; the cells' rows made at a
    threshold or matched pool the new calibration replaced stay in the file but no longer count, and
    the cells are run again at the new one."""
    from sahorizon.evaluation.calibrate import superseded
    from sahorizon.evaluation.report import load_rows
    from sahorizon.evaluation.results import EpisodeRow
    from sahorizon.rules import rule_from_dict

    checkpoint, forecaster = tiny_sa_run
    base = {"rules": ["sa", "random"], "pareto": {"exec_horizons": []}, "disturbances": {"none": {"kind": "none"}}}
    out = run_benchmark(_config(tmp_path, checkpoint, forecaster, **base))
    before = (out / "results.jsonl").read_text()
    (old,) = [json.loads(line) for line in (out / "calibration.jsonl").read_text().splitlines()]
    more = _config(tmp_path, checkpoint, forecaster, **base,
                   calibration={"episodes": 1, "confirm_episodes": 1, "max_iterations": 5, "tolerance": 0.5})
    run_benchmark(more)
    after = (out / "results.jsonl").read_text()
    assert after.startswith(before)  # nothing overwritten
    cals = [json.loads(line) for line in (out / "calibration.jsonl").read_text().splitlines()]
    assert len(cals) == 2 and cals[0] == old
    new = cals[1]["calibration"]
    # the first stage is the old calibration itself (not run again); the confirmation starts at its threshold
    assert new["seeds"] == [300000, 300001]
    n = len(old["calibration"]["history"])
    assert new["history"][:n] == old["calibration"]["history"] and new["history"][n][0] == old["calibration"]["c_att"]
    rows, calibrations = load_rows(out)
    assert len(rows) == 4 and [c.calibration.seeds for c in calibrations] == [[300000, 300001]]
    for row in rows:  # every counted row was made at the latest calibration
        rule = rule_from_dict(row.spec["rule"])
        assert rule.c_att == new["c_att"] if row.cell.rule == "sa" else rule.values == tuple(new["horizons"])
    latest = {c.key.key(): c for c in calibrations}
    stale = [r for r in map(EpisodeRow.from_dict, map(json.loads, before.splitlines())) if superseded(r, latest)]
    assert {r.cell.rule for r in stale} >= {"random"}  # its pool now holds the second seed's chunks too
    assert len(after.splitlines()) - len(before.splitlines()) == len(stale)  # each stale row rerun once
    assert run_benchmark(more) and (out / "results.jsonl").read_text() == after  # and then it is done
    assert "| 2 (1 ckpt) |" in (out / "table.md").read_text()


def test_a_calibration_that_misses_a_tightened_tolerance_is_redone(tiny_sa_run, tmp_path):
    checkpoint, forecaster = tiny_sa_run
    base = {"rules": ["sa"], "pareto": {"exec_horizons": []}, "disturbances": {"none": {"kind": "none"}}}
    out = run_benchmark(_config(tmp_path, checkpoint, forecaster, **base))
    path = out / "calibration.jsonl"
    (row,) = [json.loads(line) for line in path.read_text().splitlines()]
    # as if it had met a looser tolerance: 0.4 off its target, converged
    row["calibration"].update(mean_exec_horizon=row["calibration"]["target_avg_horizon"] + 0.4, converged=True)
    path.write_text(json.dumps(row) + "\n")
    cal = {"episodes": 1, "max_iterations": 3}
    run_benchmark(_config(tmp_path, checkpoint, forecaster, **base, calibration={**cal, "tolerance": 0.5}))
    assert len(path.read_text().splitlines()) == 1  # met 0.5: kept
    run_benchmark(_config(tmp_path, checkpoint, forecaster, **base, calibration={**cal, "tolerance": 0.25}))
    assert len(path.read_text().splitlines()) == 2  # misses 0.25: redone and appended


def test_a_cell_off_target_on_the_test_seeds_is_recalibrated_once_on_more_seeds(tiny_sa_run, tmp_path, monkeypatch):
    """With ``off_target_episodes``, a calibrated cell whose test mean T_a misses T_avg by more than
    ON_TARGET is recalibrated on the widened seeds, starting at its threshold, and run again; the
    old rows stay, superseded; a second run does nothing more."""
    from sahorizon.evaluation import report
    from sahorizon.evaluation.report import load_rows

    checkpoint, forecaster = tiny_sa_run
    base = {"rules": ["sa"], "pareto": {"exec_horizons": []}, "disturbances": {"none": {"kind": "none"}}}
    cfg = _config(tmp_path, checkpoint, forecaster, **base,
                  calibration={"episodes": 1, "max_iterations": 4, "tolerance": 0.5, "off_target_episodes": 1})
    out = run_benchmark(cfg)
    path = out / "calibration.jsonl"
    (row,) = [json.loads(line) for line in path.read_text().splitlines()]
    row["calibration"]["c_att"] = 1e-6  # as if the threshold had not carried over: every chunk at t_min
    path.write_text(json.dumps(row) + "\n")
    monkeypatch.setattr(report, "ON_TARGET", 1.0)
    run_benchmark(cfg)  # the cell runs again at 1e-6 (T_a 1, 3 off T_avg 4), then is widened
    cals = [json.loads(line) for line in path.read_text().splitlines()]
    assert len(cals) == 2 and cals[1]["calibration"]["seeds"] == [300000, 300001]
    assert 1e-6 in [c for c, _ in cals[1]["calibration"]["history"]] and cals[1]["calibration"]["c_att"] != 1e-6
    after = (out / "results.jsonl").read_text()
    assert len(after.splitlines()) == 6  # the first 2, the 2 at 1e-6, the 2 at the widened threshold
    rows, _ = load_rows(out)
    assert len(rows) == 2 and all(r.spec["rule"]["c_att"] == cals[1]["calibration"]["c_att"] for r in rows)
    run_benchmark(cfg)  # widened once: nothing more, even if still off target
    assert len(path.read_text().splitlines()) == 2 and (out / "results.jsonl").read_text() == after
    with pytest.raises(ValueError, match="test and calibration seeds overlap"):
        _config(tmp_path, checkpoint, forecaster, **base, seed_start=300001,
                calibration={"episodes": 1, "off_target_episodes": 1})


def test_headline_cells_get_more_seeds_the_same_for_every_rule(tmp_path):
    cfg = BenchmarkConfig.from_dict({
        "out": "x", "rules": ["fixed", "oracle"], "episodes": 3, "target_avg_horizon": 16,
        "pareto": {"exec_horizons": [4]}, "headline": {"episodes": 5, "disturbances": ["moving"]},
        "disturbances": {"none": {"kind": "none"}, "moving": {"kind": "moving"}},
        "tasks": {"lift": {"checkpoints": ["c"]}}})
    seeds = {(c.disturbance, c.rule, c.horizon): len(cfg.cell_seeds(c)) for c in cells(cfg)}
    assert seeds == {("none", "fixed", 16): 3, ("none", "oracle", 16): 3, ("none", "fixed", 4): 3,
                     ("moving", "fixed", 16): 5, ("moving", "oracle", 16): 5, ("moving", "fixed", 4): 3}
    assert cfg.seeds == range(100000, 100005)
    assert BenchmarkConfig.from_dict(cfg.to_dict()) == cfg
    base = {"out": "x", "rules": ["fixed"], "episodes": 3, "tasks": {"lift": {"checkpoints": ["c"]}}}
    for headline, message in (({"episodes": 5, "disturbances": ["moving"]}, r"headline.disturbances \['moving'\]"),
                              ({"episodes": 2, "disturbances": ["none"]}, r"headline.episodes \(2\) must be at least"),
                              ({"episode": 5}, "did you mean 'episodes'"),
                              ({"episodes": "many", "disturbances": []}, "headline.episodes: expected a whole number")):
        with pytest.raises(ValueError, match=message):
            BenchmarkConfig.from_dict({**base, "headline": headline})


def test_a_consistency_student_runs_through_calibration_and_the_sa_rule(tiny_sa_run, tmp_path):
    """Issue H: another policy family needs no benchmark change (the student of the tiny teacher)."""
    from sahorizon.policies import ConsistencyPolicy, load_policy, save_policy

    checkpoint, forecaster = tiny_sa_run
    student = save_policy(ConsistencyPolicy.from_teacher(load_policy(checkpoint)), tmp_path / "student")
    cfg = BenchmarkConfig.from_dict({
        "out": str(tmp_path / "bench"), "target_avg_horizon": 4, "episodes": 1, "max_steps": 16,
        "rules": ["fixed", "sa"], "calibration": {"episodes": 1, "max_iterations": 4, "tolerance": 1.5},
        "tasks": {"lift": {"checkpoints": [str(student)], "forecaster": str(forecaster)}}})
    out = run_benchmark(cfg)
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert {r["cell"]["rule"] for r in rows} == {"fixed", "sa"}
    assert all(r["cell"]["checkpoint"].endswith("student") for r in rows)
    (sa,) = [r for r in rows if r["cell"]["rule"] == "sa"]
    assert all(len(c["info"]["forecast"]) == 8 for c in sa["chunks"])
    # CP-3 from the same checkpoint: the task entry's sampler overrides reach every episode
    cp3 = BenchmarkConfig.from_dict({
        "out": str(tmp_path / "bench3"), "target_avg_horizon": 4, "episodes": 1, "max_steps": 16, "rules": ["fixed"],
        "tasks": {"lift": {"checkpoints": [str(student)], "sampler": "cp", "num_inference_steps": 3}}})
    assert cp3.to_dict()["tasks"]["lift"]["num_inference_steps"] == 3
    (row,) = [json.loads(line) for line in (run_benchmark(cp3) / "results.jsonl").read_text().splitlines()]
    assert (row["spec"]["sampler"], row["spec"]["num_inference_steps"]) == ("cp", 3)
    with pytest.raises(ValueError, match="num_inference_steps must be >= 1"):
        BenchmarkConfig.from_dict({"out": str(tmp_path / "b"), "tasks": {"lift": {"checkpoints": ["x"],
                                                                                   "num_inference_steps": 0}}})
