"""Where a rule's samplings go, episode by episode (issues G and H: how dvac adapts with CP's few steps).

A rule calibrated to T_avg 16 matches the samplings of fixed 16 over all of a cell's chunks, not in
each episode. This prints, per cell of a benchmark folder, how the episodes' own mean T_a spread:
how many episodes resampled almost every step (own mean T_a <= ``--short``), how many ran nearly
open loop (>= ``--long``), the success of each group, and the share of the cell's samplings that
went to failed episodes. Observational: an episode that resampled every step may have failed
because it was lost, not because it resampled.

``--calibration`` reads the calibration episodes at each calibrated rule's final threshold (on the
calibration seeds) instead of the test rows, for cells whose test episodes are not run yet::

    .venv/bin/python benchmarks/episode_horizons.py results/can_cp_v_rules [--rule dvac] [--calibration]
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

from sahorizon.evaluation.benchmark import CALIBRATION_EPISODES
from sahorizon.evaluation.calibrate import latest
from sahorizon.evaluation.report import load_rows
from sahorizon.evaluation.results import EpisodeRow, calibration_log, episode_log
from sahorizon.rules import rule_from_dict


def _at(spec: dict, threshold: float) -> dict:
    """``spec`` (an episode spec's identity) with its rule's threshold set to ``threshold``."""
    return {**spec, "rule": rule_from_dict(spec["rule"]).with_threshold(threshold).to_dict()}


def calibration_groups(folder: Path, rule: str | None) -> dict[tuple, list[EpisodeRow]]:
    """Calibration episodes at each key's latest calibrated threshold, on its seeds, keyed like the
    test cells."""
    episodes = episode_log(folder, CALIBRATION_EPISODES).read()
    groups: dict[tuple, list[EpisodeRow]] = {}
    for row in latest(calibration_log(folder).read()).values():
        key, cal = row.key, row.calibration
        if (rule is not None and key.rule != rule) or not row.spec:
            continue
        spec, seeds = _at(row.spec, cal.c_att), set(cal.seeds)
        chosen = {r.seed: r for r in episodes if r.seed in seeds and r.spec == spec}
        groups[(key.task, key.disturbance, key.rule, key.coherence, key.target_avg_horizon)] = [
            chosen[s] for s in sorted(chosen)]
    return groups


def test_groups(folder: Path, rule: str | None) -> dict[tuple, list[EpisodeRow]]:
    rows, _ = load_rows(folder)
    groups: dict[tuple, list[EpisodeRow]] = defaultdict(list)
    for r in rows:
        c = r.cell
        if rule is None or c.rule == rule:
            groups[(c.task, c.disturbance, c.rule, c.coherence, c.horizon)].append(r)
    return dict(groups)


def line(name: tuple, episodes: list[EpisodeRow], short: float, long: float) -> str:
    own = np.array([np.mean([c.exec_horizon for c in r.chunks]) if r.chunks else np.nan for r in episodes])
    samplings = np.array([len(r.chunks) for r in episodes])
    success = np.array([bool(r.success) for r in episodes])
    pooled = sum(int(c.exec_horizon) for r in episodes for c in r.chunks) / max(1, samplings.sum())

    def group(mask: np.ndarray) -> str:
        n = int(mask.sum())
        share = samplings[mask].sum() / max(1, samplings.sum())
        return f"{n}: {success[mask].mean():.2f} success, {share:.0%} of samplings" if n else "0"

    failed_share = samplings[~success].sum() / max(1, samplings.sum())
    task, dist, rule, coherence, horizon = name
    return (f"| {task} | {dist} | {rule} | {coherence} | {horizon} | {len(episodes)} | {success.mean():.2f} | {pooled:.2f} "
            f"| {group(own <= short)} | {group((own > short) & (own < long))} | {group(own >= long)} "
            f"| {failed_share:.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folder", type=Path, help="a benchmark's results folder")
    ap.add_argument("--rule", help="only this rule's cells (default: every rule)")
    ap.add_argument("--calibration", action="store_true", help="the calibration episodes at the calibrated "
                                                               "thresholds instead of the test rows")
    ap.add_argument("--short", type=float, default=4.0, help="an episode whose own mean T_a is at most this "
                                                             "resampled almost every step")
    ap.add_argument("--long", type=float, default=28.0, help="an episode whose own mean T_a is at least this "
                                                            "ran nearly open loop")
    args = ap.parse_args()
    groups = (calibration_groups if args.calibration else test_groups)(args.folder, args.rule)
    if not groups:
        raise SystemExit(f"{args.folder}: no {'calibrated ' if args.calibration else ''}cells"
                         f"{f' of rule {args.rule}' if args.rule else ''}")
    print(f"{args.folder} ({'calibration episodes at the calibrated thresholds' if args.calibration else 'test rows'})")
    print(f"| task | disturbance | rule | coherence | T_a / T_avg | episodes | success | mean T_a (pooled) "
          f"| episodes at own mean T_a <= {args.short:g} | between | >= {args.long:g} | samplings in failed episodes |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in sorted(groups, key=str):
        if groups[name]:
            print(line(name, groups[name], args.short, args.long))


if __name__ == "__main__":
    main()
