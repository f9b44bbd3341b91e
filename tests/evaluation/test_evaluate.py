import json

import pytest

from sahorizon.evaluation.evaluate import EvalConfig, read_results, summarize, wilson_interval
from sahorizon.evaluation.results import EpisodeRow
from sahorizon.execution import ChunkRecord


def test_wilson_interval_is_sane_at_the_edges():
    lo, hi = wilson_interval(50, 50)
    assert hi == 1.0 and 0.9 < lo < 0.95
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and 0.2 < hi < 0.35
    lo, hi = wilson_interval(45, 50)
    assert lo < 0.9 < hi


def test_summary_of_rows():
    rows = [
        EpisodeRow(1, True, 40, 3, 16.0, 0.05, [ChunkRecord(0, 16, 0.05, 0.0)] * 3),
        EpisodeRow(2, False, 400, 25, 16.0, 0.07, [ChunkRecord(0, 16, 0.07, 0.0)] * 25),
    ]
    s = summarize(rows)
    assert (s.episodes, s.successes, s.success_rate) == (2, 1, 0.5)
    assert s.mean_length == 220 and s.samplings_per_episode == 14 and s.mean_exec_horizon == 16
    assert 50 < s.sample_ms_mean < 70


def test_results_of_another_evaluation_are_refused(tmp_path):
    cfg = EvalConfig(tmp_path / "ckpt", "lift", 16, episodes=2)
    other = EvalConfig(tmp_path / "ckpt", "lift", 8, episodes=2)
    out = tmp_path / "r.jsonl"
    row = EpisodeRow(100000, True, 40, 3, 16.0, 0.05, eval=other.identity())
    out.write_text(json.dumps(row.to_dict()) + "\n" + '{"seed": 1')
    with pytest.raises(ValueError, match="another evaluation"):
        read_results(out, cfg.identity())
    assert len(read_results(out, other.identity())) == 1  # the cut-off last line is dropped


def test_eval_config_validation(tmp_path):
    with pytest.raises(ValueError, match="exec_horizon"):
        EvalConfig(tmp_path, "lift", 0)
    with pytest.raises(KeyError):
        EvalConfig(tmp_path, "lfit", 8)
    assert list(EvalConfig(tmp_path, "lift", 8, episodes=3).seeds) == [100000, 100001, 100002]


def test_rows_record_paths_relative_to_the_project(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs" / "p").mkdir(parents=True)
    assert EvalConfig(tmp_path / "runs" / "p", "lift", 8).identity()["checkpoint"] == "runs/p"
    assert EvalConfig("runs/p", "lift", 8).identity()["checkpoint"] == "runs/p"
