"""Where do a policy's failed episodes go wrong? Issue H's question for Can's CP-1 student.

Replays benchmark episodes (same env seed, same sampling generator, fixed T_a, undisturbed,
``rollout`` itself) while recording the object and the end effector at every step, and sorts each
episode into the phase it ended in:

- ``never lifted``: the object never rose 3 cm above its starting height;
- ``dropped``: it was lifted, then came back below 1 cm above its start away from success;
- ``carried``: lifted and still above the table at the step limit (never released where it counts);
- on ToolHang, where the frame is grasped first, the grasp metrics read the frame, and a failure is
  ``frame not stood`` (never assembled in its mount), ``stood, tool never lifted`` or ``stood, tool
  lifted`` (lifted 3 cm, never hung).

With it, per episode: the step of the first gripper close, the end effector's horizontal offset
from the object's centre and its height above it at that close (cm), how many times the gripper
closed while the object was still on the table (grasp attempts), the executed gripper changes, and
how sharply the first close switches (``close_ramp_steps``: steps from the last command at or below
-0.9 to the first at or above +0.9; 1 is a clean switch), and for each quaternion in the observation
(``tasks.quaternion_starts``) how often its sign flipped between steps (``rotation.sign_flips``) in
the whole episode, up to the first close and within 16 steps of it (``quat_flips``).
A policy's episodes can be checked against committed rows (``--expect ROWS``: each replayed outcome
must equal the row's; on Can's rows all 200 did, though 9 of them changed the gripper a different
number of times than their rows say, so a replay is the benchmark's episode in outcome, not always
step for step). Rows go to ``OUT/rows.jsonl`` with
the settings in ``OUT/config.json``; a summary per policy is printed::

    .venv/bin/python benchmarks/failure_phases.py --task can --seeds 100000-100099 \\
        --policy student=artifacts/can_cp_v:cp:1 --policy teacher=artifacts/can_policy_v \\
        --expect student=results/can_cp_v1/results.jsonl --out results/can_cp_v_phases
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from sahorizon.attention.diagnose import gripper_events
from sahorizon.coherence import gripper_changes
from sahorizon.data.rotation import sign_flips
from sahorizon.envs.disturbance import make_env
from sahorizon.evaluation.jobs import SamplerOverride
from sahorizon.evaluation.results import episode_log
from sahorizon.evaluation.rollout import rollout
from sahorizon.policies import load_policy
from sahorizon.progress import ProgressBars, emit
from sahorizon.rules import FixedSpec
from sahorizon.tasks import quaternion_starts

LIFTED, ON_TABLE = 0.03, 0.01  # m above the object's starting height
# ToolHang's object vector (tasks.TASKS): the base's, the frame's and the tool's poses (14 each: position,
# quaternion, both relative to the hand), then frame_is_assembled and tool_on_frame. The frame is grasped
# first, so its position is the one the grasp metrics read there; elsewhere the object's own (its first 3).
FIRST_GRASPED = {"tool_hang": slice(14, 17)}
TOOL_HANG_TOOL_Z, TOOL_HANG_ASSEMBLED = 30, -2
PHASES = ("never lifted", "dropped", "carried")
TOOL_HANG_PHASES = ("frame not stood", "stood, tool never lifted", "stood, tool lifted")
SURE = 0.9  # a gripper command at least this far from 0 is a decided one


class Recorder:
    """The env, with every observation and executed action kept (``rollout`` sees the same env).

    ``deadband`` > 0 holds the gripper command until the policy's crosses ±deadband (hysteresis:
    +1 from a command >= deadband until one <= -deadband, the gripper open at reset), so a smeared
    switch closes at its decided end rather than at its sign change; robosuite's Panda gripper moves
    by the command's sign alone, so deadband 0 executes the policy's actions unchanged."""

    def __init__(self, env, deadband: float = 0.0):
        self.env, self.obs, self.actions, self.deadband = env, [], [], deadband
        self.max_steps = env.max_steps
        self.held = -1.0

    def reset(self, seed: int):
        obs = self.env.reset(seed)
        self.obs, self.actions, self.held = [obs], [], -1.0
        return obs

    def step(self, action):
        action = np.array(action, np.float64)  # (7,)
        if self.deadband > 0:
            if action[-1] >= self.deadband:
                self.held = 1.0
            elif action[-1] <= -self.deadband:
                self.held = -1.0
            action[-1] = self.held
        result = self.env.step(action)
        self.actions.append(action)
        self.obs.append(result.obs)
        return result


def tool_hang_stage(obs: list[dict]) -> str:
    """How far a failed ToolHang episode got: the frame stood in its mount or not, the tool lifted or not."""
    o = np.array([x["object"] for x in obs])  # (T+1, 44)
    if not (o[:, TOOL_HANG_ASSEMBLED] > 0.5).any():
        return TOOL_HANG_PHASES[0]
    tool_rise = o[:, TOOL_HANG_TOOL_Z] - o[0, TOOL_HANG_TOOL_Z]
    return TOOL_HANG_PHASES[2] if (tool_rise > LIFTED).any() else TOOL_HANG_PHASES[1]


def phases(obs: list[dict], actions: list[np.ndarray], success: bool, task: str = "can") -> dict:
    """One episode's phase summary from its observations ``T+1 x {key: (D,)}`` and actions ``(T, 7)``;
    on ToolHang the grasp metrics read the frame, and a failure's phase is :func:`tool_hang_stage`."""
    obj = np.array([o["object"][FIRST_GRASPED.get(task, slice(0, 3))] for o in obs])  # (T+1, 3)
    eef = np.array([o["robot0_eef_pos"] for o in obs])  # (T+1, 3)
    acts = np.array(actions)  # (T, 7); a rollout takes at least one step
    grip = acts[:, -1]  # (T,) > 0 closed
    rise = obj[:, 2] - obj[0, 2]
    lifted = np.flatnonzero(rise > LIFTED)
    closes = ([0] if grip[0] > 0 else []) + [t for t, kind in gripper_events(acts) if kind == "grasp"]
    on_table = [int(t) for t in closes if rise[t] < ON_TABLE]
    first = closes[0] if closes else None
    row = {"success": bool(success), "steps": len(actions), "lifted": bool(len(lifted)),
           "first_lift": int(lifted[0]) if len(lifted) else None, "first_close": first,
           "grasp_attempts": len(on_table), "gripper_changes": gripper_changes(acts)}
    if first is not None:
        before = np.flatnonzero(grip[:first] <= -SURE)
        after = np.flatnonzero(grip[first:] >= SURE)
        if len(before) and len(after):  # steps from the last sure-open command to the first sure-closed one
            row["close_ramp_steps"] = int(first + after[0] - before[-1])
        offset = eef[first] - obj[first]
        row["close_offset_cm"] = round(float(np.linalg.norm(offset[:2])) * 100, 3)
        row["close_height_cm"] = round(float(offset[2]) * 100, 3)
    for key, start in quaternion_starts({k: len(v) for k, v in obs[0].items() if np.ndim(v) == 1}, task):
        at = sign_flips(np.array([o[key][start:start + 4] for o in obs]))  # steps where the policy's input flipped
        row.setdefault("quat_flips", {})[f"{key}[{start}]"] = {
            "flips": len(at), "before_first_close": int((at <= first).sum()) if first is not None else len(at),
            "within_16_of_first_close": int((np.abs(at - first) <= 16).sum()) if first is not None else 0}
    if success:
        row["phase"] = "success"
    elif task == "tool_hang":
        row["phase"] = tool_hang_stage(obs)
    elif not len(lifted):
        row["phase"] = "never lifted"
    elif np.any(rise[lifted[0]:] < ON_TABLE):
        row["phase"] = "dropped"
    else:
        row["phase"] = "carried"
    return row


def parse_policy(text: str) -> tuple[str, str, str | None, int | None]:
    """``NAME=CKPT[:SAMPLER[:STEPS]]`` -> its parts."""
    name, sep, rest = text.partition("=")
    if not sep or not name or not rest:
        raise SystemExit(f"--policy {text!r}: expected NAME=CHECKPOINT[:SAMPLER[:STEPS]]")
    parts = rest.split(":")
    sampler = parts[1] if len(parts) > 1 else None
    steps = int(parts[2]) if len(parts) > 2 else None
    return name, parts[0], sampler, steps


def parse_seeds(text: str) -> list[int]:
    first, _, last = text.partition("-")
    return list(range(int(first), int(last or first) + 1))


def expected(path: Path, exec_horizon: int) -> dict[int, bool]:
    """Seed -> success of the undisturbed fixed-``exec_horizon`` rows in a committed row file."""
    out = {}
    for row in episode_log(path.parent, path.name).read():
        rule = row.spec.get("rule", {})
        if row.spec.get("disturbance", {}).get("kind", "none") == "none" and \
                rule.get("name") == "fixed" and rule.get("exec_horizon") == exec_horizon:
            out[row.seed] = row.success
    return out


def summary(name: str, rows: list[dict], task: str) -> list[str]:
    fails = [r for r in rows if not r["success"]]
    lines = [f"{name}: {len(rows) - len(fails)} / {len(rows)} succeed"]
    for phase in TOOL_HANG_PHASES if task == "tool_hang" else PHASES:
        lines.append(f"  {phase:<13}: {sum(r['phase'] == phase for r in fails)}")
    for label, group in (("successes", [r for r in rows if r["success"]]), ("failures", fails)):
        if not group:
            continue
        off = [r["close_offset_cm"] for r in group if "close_offset_cm" in r]
        attempts = [r["grasp_attempts"] for r in group]
        ramp = [r["close_ramp_steps"] for r in group if "close_ramp_steps" in r]
        height = [r["close_height_cm"] for r in group if "close_height_cm" in r]
        lines.append(f"  {label}: first close {np.median(height):.2f} cm above the object (median), offset median {np.median(off):.2f} cm (90th pct {np.percentile(off, 90):.2f}),"
                     f" close ramp median {np.median(ramp):.0f} steps, grasp attempts mean {np.mean(attempts):.2f}, gripper changes mean {np.mean([r['gripper_changes'] for r in group]):.1f}")
        for quat in group[0].get("quat_flips", {}):
            counts = [r["quat_flips"][quat] for r in group]
            lines.append(f"    {quat} sign flips: {sum(c['flips'] > 0 for c in counts)} of {len(group)} episodes have any, mean "
                         f"{np.mean([c['flips'] for c in counts]):.2f} ({np.mean([c['before_first_close'] for c in counts]):.2f} up to the first close, "
                         f"{np.mean([c['within_16_of_first_close'] for c in counts]):.2f} within 16 steps of it)")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="can", help="Task (default can).")
    ap.add_argument("--seeds", default="100000-100099", help="Env seeds FIRST-LAST (default: the test seeds 100000-100099).")
    ap.add_argument("--policy", action="append", required=True, help="NAME=CHECKPOINT[:SAMPLER[:STEPS]] (repeatable).")
    ap.add_argument("--exec-horizon", type=int, default=16, help="Fixed T_a (default 16).")
    ap.add_argument("--deadband", type=float, nargs="+", default=[0.0],
                    help="Gripper dead-bands to replay each policy with (Recorder; default 0: unchanged).")
    ap.add_argument("--expect", action="append", default=[], help="NAME=ROWS: the replay must reproduce these rows' outcomes.")
    ap.add_argument("--out", type=Path, required=True, help="Folder for rows.jsonl and config.json.")
    ap.add_argument("--overwrite", action="store_true", help="Replace OUT's rows if it has some.")
    args = ap.parse_args(argv)
    if any(band < 0 or band >= 1 for band in args.deadband):
        raise SystemExit(f"--deadband {args.deadband}: each must lie in [0, 1)")
    if (args.out / "rows.jsonl").exists() and not args.overwrite:
        raise SystemExit(f"{args.out / 'rows.jsonl'} exists; pass --overwrite to replace it")

    import torch
    torch.set_num_threads(1)
    policies = [parse_policy(p) for p in args.policy]
    expects = {}
    for text in args.expect:
        name, _, path = text.partition("=")
        if not episode_log(Path(path).parent, Path(path).name).exists():  # the plain file or its xz segments
            raise SystemExit(f"--expect {text!r}: no row file {path}")
        expects[name] = expected(Path(path), args.exec_horizon)
    seeds = parse_seeds(args.seeds)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "config.json").write_text(json.dumps({k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}, indent=1))
    base = make_env(args.task)
    rule = FixedSpec(exec_horizon=args.exec_horizon)
    all_rows, mismatches = [], 0
    with (args.out / "rows.jsonl").open("w") as fh:
        for name, ckpt, sampler, steps in policies:
            policy = load_policy(ckpt)
            if sampler is not None or steps is not None:
                policy = SamplerOverride(policy, sampler, steps)
            for band in args.deadband:
                env = Recorder(base, band)
                label = name if band == 0 else f"{name} deadband {band:g}"
                rows = []
                progress = ProgressBars()
                for i, seed in enumerate(seeds):
                    result = rollout(env, policy, rule.build(seed), seed)
                    row = {"policy": name, "checkpoint": ckpt, "sampler": sampler, "num_inference_steps": steps,
                           "seed": seed, "deadband": band, **phases(env.obs, env.actions, result.success, args.task)}
                    want = expects.get(name, {}).get(seed) if band == 0 else None  # rows hold no dead-band
                    if want is not None and want != result.success:
                        mismatches += 1
                        row["mismatch"] = True
                    rows.append(row)
                    fh.write(json.dumps(row) + "\n")
                    fh.flush()
                    emit(progress, label, i + 1, len(seeds), f"{sum(r['success'] for r in rows)} succeeded", "episode")
                all_rows.append((label, rows))
    for name, rows in all_rows:
        print("\n".join(summary(name, rows, args.task)))
    if mismatches:
        print(f"{mismatches} replayed outcomes differ from the --expect rows", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
