"""Table aggregation on a hand-made results file."""

import numpy as np
import pytest

from sahorizon.evaluation.report import differences, markdown_table, newcombe_interval, summarize_cells
from sahorizon.evaluation.results import CellKey, EpisodeRow, episode_log
from sahorizon.execution import ChunkRecord


def _row(task, dist, rule, ckpt, seed, success, horizons):
    chunks = [ChunkRecord(0, h, 0.0, 0.0) for h in horizons]
    return EpisodeRow(seed, success, 10 * len(horizons), len(horizons), float(np.mean(horizons or [0])), 0.0,
                      chunks, cell=CellKey(task, dist, rule, 16, ckpt))


def test_summary_over_checkpoints_and_pooled(tmp_path):
    rows = []
    # fixed: ckpt a 3/4, ckpt b 1/4; sa: a 4/4, b 2/4
    for ckpt, wins in (("a", [1, 1, 1, 0]), ("b", [1, 0, 0, 0])):
        rows += [_row("lift", "moving", "fixed", ckpt, s, bool(w), [16, 16]) for s, w in enumerate(wins)]
    for ckpt, wins in (("a", [1, 1, 1, 1]), ("b", [1, 1, 0, 0])):
        rows += [_row("lift", "moving", "sa", ckpt, s, bool(w), [4, 28, 16]) for s, w in enumerate(wins)]
    log = episode_log(tmp_path)
    for r in rows:
        log.append(r)
    assert log.read() == rows  # the rows round-trip through their JSON lines
    rows = log.read()
    summaries = {s.rule: s for s in summarize_cells(rows)}
    fixed, sa = summaries["fixed"], summaries["sa"]
    assert fixed.episodes == 8 and fixed.successes == 4 and fixed.checkpoints == 2
    assert fixed.success_mean == pytest.approx(0.5) and fixed.success_std == pytest.approx(np.std([0.75, 0.25], ddof=1))
    assert sa.success_mean == pytest.approx(0.75) and sa.mean_exec_horizon == pytest.approx(16.0)
    assert sa.samplings_per_episode == 3 and fixed.ci95[0] < 0.5 < fixed.ci95[1]
    (diff,) = differences(list(summaries.values()))
    assert diff.rule == "sa" and diff.difference == pytest.approx(0.25)
    assert diff.ci95[0] < 0.25 < diff.ci95[1]
    table = markdown_table(list(summaries.values()), [diff])
    assert "| lift | moving | sa | 16 | 0.75 ± 0.35 |" in table and "+0.25" in table


def test_newcombe_interval_known_values():
    # Newcombe (1998) table II example (a): 56/70 vs 48/80 -> [0.0524, 0.3339]
    lo, hi = newcombe_interval(56, 70, 48, 80)
    assert lo == pytest.approx(0.0524, abs=1e-3) and hi == pytest.approx(0.3339, abs=1e-3)


def test_horizon_and_delay_of_the_chunk_running_when_the_disturbance_hit():
    from sahorizon.evaluation.report import _trigger_horizon, reaction_delay

    row = _row("lift", "jumping", "sa", "a", 0, True, [])
    row.chunks = [ChunkRecord(0, 10, 0.0, 0.0), ChunkRecord(10, 3, 0.0, 0.0), ChunkRecord(13, 20, 0.0, 0.0)]
    row.meta = {"disturbance": {"trigger_step": 12}}
    assert _trigger_horizon(row) == 3
    assert reaction_delay(row) == 1  # o_12 shows it; the next chunk is sampled from o_13
    row.meta["disturbance"]["trigger_step"] = 13
    assert _trigger_horizon(row) == 20 and reaction_delay(row) == 20
    row.meta["disturbance"]["trigger_step"] = None
    assert _trigger_horizon(row) is None and reaction_delay(row) is None


def test_delay_table_bins_by_quarters_of_the_horizon():
    from sahorizon.evaluation.report import delay_bins, delay_table

    assert delay_bins(16) == [1, 5, 9, 13, 17, 10**9]
    rows = []
    for seed, (trigger, success) in enumerate([(2, True), (6, False), (14, True), (None, False)]):
        row = _row("lift", "jumping", "fixed", "a", seed, success, [16, 16])
        row.cell = CellKey("lift", "jumping", "fixed", 16, "a", disturbance_config={"kind": "jumping"})
        row.chunks = [ChunkRecord(0, 16, 0.0, 0.0), ChunkRecord(16, 16, 0.0, 0.0)]
        row.meta = {"disturbance": {"trigger_step": trigger}}
        rows.append(row)
    rows.append(_row("lift", "none", "fixed", "a", 9, True, [16]))  # undisturbed: left out
    table = delay_table(rows)
    # delays: 16 - 2 = 14, 16 - 6 = 10, 16 - 14 = 2
    assert "| lift | jumping | fixed | 16 | 1–4 | 1 | 1.00 |" in table
    assert "| lift | jumping | fixed | 16 | 9–12 | 1 | 0.00 |" in table
    assert "| lift | jumping | fixed | 16 | 13–16 | 1 | 1.00 |" in table
    assert "| lift | jumping | fixed | 16 | never acted | 1 | – | – |" in table and "| none |" not in table


def test_cells_on_the_same_seeds_get_paired_differences():
    rows = []
    for seed, (f, s) in enumerate([(1, 1), (1, 1), (0, 1), (0, 1), (0, 1), (1, 0), (0, 0), (1, 1)]):
        rows.append(_row("lift", "jumping", "fixed", "a", seed, bool(f), [16]))
        rows.append(_row("lift", "jumping", "sa", "a", seed, bool(s), [16]))
    summaries = summarize_cells(rows)
    (paired,) = differences(summaries, rows)
    assert paired.paired and paired.pairs == 8 and paired.difference == pytest.approx(2 / 8)
    assert paired.p_value == pytest.approx(0.625)  # b = 3, c = 1: 2 * (1 + 4) / 16
    (unpaired,) = differences(summaries)  # without rows: the unpaired interval
    assert not unpaired.paired and (unpaired.ci95[1] - unpaired.ci95[0]) > (paired.ci95[1] - paired.ci95[0])
    table = markdown_table(summaries, [paired])
    assert "95 % CI (Newcombe, paired)" in table and "| 0.625 | 8 |" in table


def test_the_fixed_front_is_paired_against_fixed_at_t_avg_on_the_seeds_it_shares():
    def row(rule, horizon, seed, success):
        return EpisodeRow(seed, success, 10, 1, float(horizon), 0.0, [ChunkRecord(0, horizon, 0.0, 0.0)],
                          cell=CellKey("lift", "jumping", rule, horizon, "a"))

    fixed16 = [1, 1, 0, 0, 1, 0]  # a headline cell: six seeds
    rows = [row("fixed", 16, s, bool(w)) for s, w in enumerate(fixed16)]
    rows += [row("sa", 16, s, bool(w)) for s, w in enumerate([1, 0, 1, 0, 1, 1])]
    rows += [row("fixed", 4, s, bool(w)) for s, w in enumerate([1, 1, 1, 1])]  # the front: four of them
    diffs = {d.rule: d for d in differences(summarize_cells(rows), rows)}
    assert set(diffs) == {"sa", "fixed 4"}
    assert diffs["sa"].pairs == 6 and diffs["sa"].difference == pytest.approx(1 / 6)
    front = diffs["fixed 4"]
    assert front.horizon == 16 and front.pairs == 4 and front.difference == pytest.approx(2 / 4)  # seeds 2, 3


def test_a_calibrated_cell_off_its_target_is_marked():
    from sahorizon.evaluation.report import CellSummary, off_target

    def cell(rule, achieved):
        return CellSummary("lift", "none", rule, 16, "global", 1, 10, 5, 0.5, 0.0, (0.2, 0.8), achieved, 10.0, 100.0)

    assert off_target(cell("sa", 15.2)) and off_target(cell("dvac:wide + inpaint4", 17.0))
    assert not off_target(cell("sa", 15.6)) and not off_target(cell("fixed", 4.0))
    assert not off_target(cell("near_far", 7.5))  # calibrated on nothing: its horizon is a label
