"""Tables from benchmark result lines (paper Tables I–II): success per cell and rule differences.

A cell is (task, disturbance, rule, horizon); within it each checkpoint (one per training seed,
or several best checkpoints) has a success rate over its episodes. The table gives the mean ±
standard deviation of those rates (the paper's statistic), the pooled rate's 95 % Wilson
interval, the achieved mean T_a (pooled over chunks) and the samplings per episode. Differences
(SA − fixed, random − fixed) at the same T_avg are paired when the two cells ran on the same
(checkpoint, seed) pairs, as a benchmark's cells do: the paired difference with Newcombe's paired
interval and McNemar's exact p (:mod:`sahorizon.evaluation.stats`); cells that share no seeds get
Newcombe's unpaired interval for a difference of two proportions (from the two Wilson intervals).
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from sahorizon.evaluation.calibrate import current_rows, latest
from sahorizon.evaluation.evaluate import wilson_interval
from sahorizon.evaluation.results import CalibrationRow, EpisodeRow, calibration_log, episode_log, unique
from sahorizon.evaluation.stats import episodes_for_half_width, mcnemar_exact, pair, paired_interval
from sahorizon.execution import ChunkRecord
from sahorizon.rules import RULES, base_rule


ON_TARGET = 0.5  # steps: how far a calibrated cell's achieved mean T_a may lie from its T_avg
POWER_HALF_WIDTH = 0.05  # the paired half-width issue G asks of the headline pairs ("pairs for" column)


@dataclass
class CellSummary:
    task: str
    disturbance: str
    rule: str
    horizon: int  # T_a (fixed) or T_avg (sa, random)
    protocol: str
    checkpoints: int
    episodes: int
    successes: int
    success_mean: float  # mean over checkpoints
    success_std: float  # std over checkpoints (0 with one)
    ci95: tuple[float, float]  # Wilson, pooled episodes
    mean_exec_horizon: float  # pooled over chunks
    samplings_per_episode: float
    mean_length: float
    trigger_exec_horizon: float = float("nan")  # mean T_a of the chunk running when a disturbance first hit

    @property
    def rate(self) -> float:
        return self.successes / self.episodes if self.episodes else float("nan")


@dataclass
class Difference:
    task: str
    disturbance: str
    horizon: int
    rule: str  # the rule compared with fixed
    difference: float  # rate(rule) - rate(fixed), pooled episodes
    ci95: tuple[float, float]
    pairs: int = 0  # episodes paired by (checkpoint, seed); 0: the cells share no seeds
    p_value: float = float("nan")  # exact McNemar, paired only
    discordance: float = float("nan")  # share of pairs the two rules disagree on, paired only

    def pairs_for(self, half_width: float = POWER_HALF_WIDTH) -> int | None:
        """Pairs for a 95 % half-width of ``half_width``, with these pairs as the pilot (paired only)."""
        if not self.paired:
            return None
        return episodes_for_half_width(self.discordance, half_width, self.difference)

    @property
    def paired(self) -> bool:
        return self.pairs > 0


def summarize_cells(rows: list[EpisodeRow]) -> list[CellSummary]:
    groups: dict[tuple, list[EpisodeRow]] = defaultdict(list)
    for r in rows:
        c = r.cell
        groups[(c.task, c.disturbance, c.variant, c.horizon, c.protocol)].append(r)
    out = []
    for (task, dist, rule, horizon, protocol), group in sorted(groups.items()):
        per_ckpt: dict[str, list[bool]] = defaultdict(list)
        for r in group:
            per_ckpt[r.cell.checkpoint].append(bool(r.success))
        rates = [float(np.mean(v)) for v in per_ckpt.values()]
        horizons = [c.exec_horizon for r in group for c in r.chunks]
        succ = sum(bool(r.success) for r in group)
        at_trigger = [t for t in (_trigger_horizon(r) for r in group) if t is not None]
        out.append(CellSummary(
            task, dist, rule, horizon, protocol, len(per_ckpt), len(group), succ,
            float(np.mean(rates)), float(np.std(rates, ddof=1)) if len(rates) > 1 else 0.0,
            wilson_interval(succ, len(group)),
            float(np.mean(horizons)) if horizons else float("nan"),
            float(np.mean([r.num_samplings for r in group])), float(np.mean([r.length for r in group])),
            float(np.mean(at_trigger)) if at_trigger else float("nan")))
    return out


def _trigger_horizon(row: EpisodeRow) -> int | None:
    chunk = trigger_chunk(row)
    return None if chunk is None else int(chunk.exec_horizon)


def trigger_chunk(row: EpisodeRow) -> ChunkRecord | None:
    """The chunk being executed when the disturbance first acted (it is blind to it until resampling).

    The disturbance acts after control step ``trigger_step`` (1-based count of steps taken), so the
    first observation that shows it is ``o_{trigger_step}``; the chunk covering that step decides
    how long the policy keeps executing without looking. None if the disturbance never acted.
    """
    trigger = row.trigger_step
    if trigger is None:
        return None
    for chunk in row.chunks:
        if chunk.step <= trigger < chunk.step + chunk.exec_horizon:
            return chunk
    return None


def reaction_delay(row: EpisodeRow) -> int | None:
    """Control steps from the disturbance's first visible observation to the next sampling (≥ 1)."""
    chunk = trigger_chunk(row)
    if chunk is None:
        return None
    return int(chunk.step + chunk.exec_horizon - row.trigger_step)


def newcombe_interval(s1: int, n1: int, s2: int, n2: int) -> tuple[float, float]:
    """95 % interval of ``s1/n1 − s2/n2`` (Newcombe 1998, method 10, from Wilson intervals)."""
    p1, p2 = s1 / n1, s2 / n2
    l1, u1 = wilson_interval(s1, n1)
    l2, u2 = wilson_interval(s2, n2)
    d = p1 - p2
    return (d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2), d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2))


def differences(summaries: list[CellSummary], rows: list[EpisodeRow] | None = None) -> list[Difference]:
    """Each rule's cell against fixed at the same horizon. With ``rows``, cells whose (checkpoint,
    seed) pairs are all among the fixed cell's, or the fixed cell's among theirs (a headline cell
    runs more seeds), get the paired difference on the seeds both hold, Newcombe's paired interval
    and McNemar's exact p (:mod:`sahorizon.evaluation.stats`); others the unpaired interval.
    Where the rules of a (task, disturbance) are held to one T_avg, each other fixed horizon (the
    front) is compared with fixed at that T_avg too, as the rule ``fixed <T_a>``."""
    fixed = {(s.task, s.disturbance, s.horizon): s for s in summaries if s.rule == "fixed"}
    outcomes: dict[tuple, dict[tuple[str, int], bool]] = defaultdict(dict)
    for r in rows or ():
        c = r.cell
        outcomes[(c.task, c.disturbance, c.label, c.horizon)][(c.checkpoint, int(r.seed))] = bool(r.success)

    def against(s: CellSummary, label: str, base: CellSummary) -> Difference:
        mine = outcomes.get((s.task, s.disturbance, "fixed" if s.rule == "fixed" else label, s.horizon))
        theirs = outcomes.get((base.task, base.disturbance, "fixed", base.horizon))
        # paired when one cell's seeds are all among the other's (a headline cell runs more of them)
        if mine and theirs and (mine.keys() <= theirs.keys() or theirs.keys() <= mine.keys()):
            counts = pair(mine, theirs)
            return Difference(s.task, s.disturbance, base.horizon, label, counts.difference, paired_interval(counts),
                              counts.n, mcnemar_exact(counts), counts.discordance)
        return Difference(s.task, s.disturbance, base.horizon, label, s.rate - base.rate,
                          newcombe_interval(s.successes, s.episodes, base.successes, base.episodes))

    out = []
    for s in summaries:
        base = fixed.get((s.task, s.disturbance, s.horizon))
        if s.rule != "fixed" and base is not None:
            out.append(against(s, s.rule + ("" if s.protocol == "global" else f" ({s.protocol})"), base))
    # the fixed front against fixed at the adaptive rules' T_avg, where one T_avg is swept: is a shorter
    # or longer fixed horizon itself better than the one the adaptive rules are held to?
    for task, dist in dict.fromkeys((s.task, s.disturbance) for s in summaries):
        targets = {s.horizon for s in summaries if (s.task, s.disturbance) == (task, dist) and s.rule != "fixed"}
        base = fixed.get((task, dist, next(iter(targets)))) if len(targets) == 1 else None
        out += [against(s, f"fixed {s.horizon}", base) for s in summaries if base is not None and s.rule == "fixed"
                and (s.task, s.disturbance) == (task, dist) and s.horizon != base.horizon]
    return sorted(out, key=lambda d: (d.task, d.disturbance))


def markdown_table(summaries: list[CellSummary], diffs: list[Difference]) -> str:
    lines = ["| task | disturbance | rule | T_a / T_avg | success (mean ± std over checkpoints) | 95 % CI (pooled) "
             "| episodes | achieved mean T_a | samplings / episode | T_a when the disturbance hit |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for s in summaries:
        rule = s.rule if s.protocol == "global" else f"{s.rule} ({s.protocol})"
        off = " (off target)" if off_target(s) else ""
        lines.append(f"| {s.task} | {s.disturbance} | {rule} | {s.horizon} | {s.success_mean:.2f} ± {s.success_std:.2f} "
                     f"| [{s.ci95[0]:.2f}, {s.ci95[1]:.2f}] | {s.episodes} ({s.checkpoints} ckpt) "
                     f"| {s.mean_exec_horizon:.2f}{off} | {s.samplings_per_episode:.1f} "
                     f"| {'–' if np.isnan(s.trigger_exec_horizon) else f'{s.trigger_exec_horizon:.1f}'} |")
    missed = {(s.task, s.disturbance, s.horizon, s.rule if s.protocol == "global" else f"{s.rule} ({s.protocol})")
              for s in summaries if off_target(s)}
    diffs = [replace(d, rule=f"{d.rule} (off target)") if (d.task, d.disturbance, d.horizon, d.rule) in missed else d
             for d in diffs]  # not a comparison at equal cost: marked, as in the table above
    if diffs and all(d.paired for d in diffs):
        lines += ["", "| task | disturbance | T_avg | rule − fixed | paired difference | 95 % CI (Newcombe, paired) "
                  f"| McNemar exact p | pairs | discordant | pairs for ±{POWER_HALF_WIDTH:.2f} |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for d in diffs:
            lines.append(f"| {d.task} | {d.disturbance} | {d.horizon} | {d.rule} | {d.difference:+.2f} "
                         f"| [{d.ci95[0]:+.2f}, {d.ci95[1]:+.2f}] | {d.p_value:.3g} | {d.pairs} | {d.discordance:.2f} "
                         f"| {d.pairs_for()} |")
    elif diffs:
        lines += ["", "| task | disturbance | T_avg | rule − fixed | difference | 95 % CI (Newcombe) | paired |",
                  "|---|---|---|---|---|---|---|"]
        for d in diffs:
            paired = f"yes, {d.pairs} pairs, McNemar p {d.p_value:.3g}" if d.paired else "no (cells share no seeds)"
            lines.append(f"| {d.task} | {d.disturbance} | {d.horizon} | {d.rule} | {d.difference:+.2f} "
                         f"| [{d.ci95[0]:+.2f}, {d.ci95[1]:+.2f}] | {paired} |")
    return "\n".join(lines) + "\n"


def off_target(summary: CellSummary) -> bool:
    """A calibrated rule's cell whose test episodes averaged a T_a outside T_avg ± :data:`ON_TARGET`:
    its threshold did not carry over from the calibration seeds, so it is not compared at equal cost
    (issue G: recalibrate such a cell, with more calibration episodes, before reporting it)."""
    spec = RULES.get(base_rule(summary.rule.split(" + ")[0]))
    calibrated = spec is not None and spec.calibration != "none"
    return calibrated and summary.protocol == "global" and abs(summary.mean_exec_horizon - summary.horizon) > ON_TARGET


def write_csv(summaries: list[CellSummary], path: Path) -> None:
    with path.open("w", newline="") as fh:
        fields = list(asdict(summaries[0]).keys()) if summaries else []
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        for s in summaries:
            row = asdict(s)
            row["ci95"] = f"{s.ci95[0]:.4f};{s.ci95[1]:.4f}"
            writer.writerow(row)


def delay_bins(horizon: int) -> list[int]:
    """Left-closed edges of reaction-delay bins for a cell at ``horizon``: its quarters, e.g. 16 ->
    1-4, 5-8, 9-12, 13-16, then one bin for longer delays (adaptive rules can exceed T_avg)."""
    step = max(1, horizon // 4)
    edges = sorted({1 + i * step for i in range(4)} | {horizon + 1})
    return edges + [10**9]


def delay_table(rows: list[EpisodeRow], edges: list[int] | None = None) -> str:
    """Success by reaction delay (:func:`reaction_delay`) per disturbed cell, in Markdown.

    Observational: the delay is set by where the episode's course puts the disturbance within the
    running chunk, not randomised; episodes whose disturbance never acted are counted apart.
    """
    groups: dict[tuple, list[bool]] = defaultdict(list)
    never: dict[tuple, int] = defaultdict(int)
    for r in rows:
        c = r.cell
        if c.disturbance_config.get("kind", "none") == "none" and r.trigger_step is None:
            continue
        label = (c.task, c.disturbance, c.label, c.horizon)
        delay = reaction_delay(r)
        if delay is None:
            never[label] += 1
            continue
        bins = edges or delay_bins(c.horizon)
        b = next((i for i in range(len(bins) - 1) if bins[i] <= delay < bins[i + 1]), None)
        if b is not None:
            groups[label + (bins[b], bins[b + 1])].append(bool(r.success))
    if not groups and not never:
        return ""
    lines = ["| task | disturbance | rule | T_a / T_avg | reaction delay (steps) | episodes | success | 95 % CI (Wilson) |",
             "|---|---|---|---|---|---|---|---|"]
    for (task, dist, rule, horizon, lo, hi), wins in sorted(groups.items()):
        span = f"{lo}–{hi - 1}" if hi < 10**9 else f"≥ {lo}"
        ci = wilson_interval(sum(wins), len(wins))
        lines.append(f"| {task} | {dist} | {rule} | {horizon} | {span} | {len(wins)} | {sum(wins) / len(wins):.2f} "
                     f"| [{ci[0]:.2f}, {ci[1]:.2f}] |")
    for (task, dist, rule, horizon), n in sorted(never.items()):
        lines.append(f"| {task} | {dist} | {rule} | {horizon} | never acted | {n} | – | – |")
    return "\n".join(lines) + "\n"


def coherence_table(rows: list[EpisodeRow]) -> str:
    """How much consecutive chunks disagree, per cell, in Markdown (empty for rows recorded before
    the executor measured it): the mean jump from the previous chunk's plan to the new chunk's first
    position, the share of resamplings that flip the gripper command, and the executed gripper
    changes per episode, in successful and failed episodes (:mod:`sahorizon.coherence`)."""
    groups: dict[tuple, list[EpisodeRow]] = defaultdict(list)
    for r in rows:
        if any(c.jump is not None for c in r.chunks):
            groups[(r.cell.task, r.cell.disturbance, r.cell.label, r.cell.horizon)].append(r)
    if not groups:
        return ""
    lines = ["| task | disturbance | rule | T_a / T_avg | resamplings | mean jump (cm) | gripper flips at resampling "
             "| gripper changes / episode: successes | failures |", "|---|---|---|---|---|---|---|---|---|"]

    def changes(group: list[EpisodeRow]) -> str:
        values = [r.meta["gripper_changes"] for r in group if "gripper_changes" in r.meta]
        return f"{np.mean(values):.1f} ({len(values)})" if values else "–"

    for (task, dist, rule, horizon), group in sorted(groups.items()):
        measured = [c for r in group for c in r.chunks if c.jump is not None]
        jump = 100 * float(np.mean([c.jump for c in measured]))
        flips = float(np.mean([bool(c.gripper_flip) for c in measured]))
        lines.append(f"| {task} | {dist} | {rule} | {horizon} | {len(measured)} | {jump:.2f} | {flips:.3f} "
                     f"| {changes([r for r in group if r.success])} | {changes([r for r in group if not r.success])} |")
    return "\n".join(lines) + "\n"


def current(rows: list[EpisodeRow], calibrations: list[CalibrationRow],
            where: str | None = None) -> tuple[list[EpisodeRow], list[CalibrationRow]]:
    """What a report counts: one row per cell and seed, none made at a threshold its cell's latest
    calibration has replaced (those stay in the file), and the latest calibration of each key."""
    kept, _ = current_rows(rows, calibrations)
    return unique(kept, where), list(latest(calibrations).values())


def load_rows(directory: str | Path) -> tuple[list[EpisodeRow], list[CalibrationRow]]:
    """A benchmark folder's current episode rows (one per cell and seed, :func:`current`) and its
    latest calibration rows."""
    directory = Path(directory)
    log = episode_log(directory)
    if not log.exists():
        raise FileNotFoundError(f"{directory}: no results.jsonl rows (is it a benchmark's out or a results/ folder?)")
    rows = []
    for where, row in log.iter():
        if row.cell is None:
            raise ValueError(f"{where}: an episode row without a benchmark cell (an eval result?)")
        rows.append(row)
    return current(rows, calibration_log(directory).read())


def report_markdown(rows: list[EpisodeRow], calibrations: list[CalibrationRow], title: str | None = None) -> str:
    """The benchmark's tables from its rows alone: what ``sahorizon report`` prints (and the README
    shows), and, under a ``# Benchmark <title>`` heading, ``table.md``."""
    summaries = summarize_cells(rows)
    seeds = sorted({r.seed for r in rows})
    text = f"{len(rows)} episodes; test seeds {_seed_range(seeds)}"
    if calibrations:  # a sweep of fixed horizons calibrates nothing
        cal_seeds = sorted({s for c in calibrations for s in c.calibration.seeds})
        protocols = sorted({r.cell.protocol for r in rows if calibration_rule(r.cell.rule)} or {"global"})
        text += f"; calibration seeds {_seed_range(cal_seeds)} ({', '.join(protocols)} protocol)"
    timed = [r.episode_seconds for r in rows if r.episode_seconds is not None]
    if timed:  # what the rows cost: one worker process (one core, one torch thread) per episode
        text += (f"; {sum(timed) / 3600:.1f} core-hours for the {len(timed)} timed episodes"
                 f"{'' if len(timed) == len(rows) else ' (older rows carry no time)'}")
    header = ([f"# Benchmark {title}", ""] if title else []) + [text + "."]
    if calibrations:
        header.append("")
    for c in calibrations:
        k, cal = c.key, c.calibration
        rule = "" if k.rule == "sa" else f" [{k.rule}]"
        header.append(f"- C_att{rule} {k.task}/{k.disturbance}/T_avg {k.target_avg_horizon} "
                      f"({_run_name(k.checkpoint)}): {cal.c_att:.4g}, calibration mean T_a "
                      f"{cal.mean_exec_horizon:.2f}{'' if cal.converged else ' (NOT converged)'}")
    text = "\n".join(header) + "\n\n" + markdown_table(summaries, differences(summaries, rows))
    delays = delay_table(rows)
    if delays:
        text += ("\nSuccess by reaction delay, the steps executed blind after a disturbance first shows "
                 "(observational):\n\n" + delays)
    consistency = coherence_table(rows)
    if consistency:
        text += "\nHow consecutive chunks disagree (each new chunk against the previous one's plan for the same step):\n\n" \
                + consistency
    return text


def calibration_rule(name: str) -> bool:
    """Whether rows of rule ``name`` were calibrated (a rule no longer registered counts as not)."""
    spec = RULES.get(base_rule(name))
    return spec is not None and spec.calibration == "threshold"


def _seed_range(seeds: list[int]) -> str:
    if not seeds:
        return "none"
    contiguous = seeds[-1] - seeds[0] + 1 == len(seeds)
    return f"{seeds[0]}–{seeds[-1]}" + ("" if contiguous else f" ({len(seeds)} seeds)")


def write_report(out: str | Path, rows: list[EpisodeRow], calibrations: list[CalibrationRow],
                 plots: str | Path | None = None, title: str | None = None) -> dict[str, Path]:
    """``table.md``, ``table.csv`` in ``out`` and ``plots/*.png`` (in ``plots``, default ``out/plots``)."""
    from sahorizon.evaluation.plots import plot_all

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summaries = summarize_cells(rows)
    md = out / "table.md"
    md.write_text(report_markdown(rows, calibrations, title or out.name))
    csv_path = out / "table.csv"
    write_csv(summaries, csv_path)
    paths = {"table.md": md, "table.csv": csv_path}
    paths.update(plot_all(rows, summaries, Path(plots) if plots is not None else out / "plots"))
    return paths


def _run_name(checkpoint: str) -> str:
    """``runs/lift_s0/best`` -> ``lift_s0``; a checkpoint folder of its own keeps its name."""
    path = Path(checkpoint)
    return path.parent.name if path.name in ("best", "final") or path.name.startswith("step_") else path.name
