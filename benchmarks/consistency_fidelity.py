"""How close consistency students come to their teacher offline: the chunk each samples from the same
initial noise on held-out demonstration windows, without a rollout.

    .venv/bin/python benchmarks/consistency_fidelity.py --teacher artifacts/lift_policy \\
        --data data/lift.hdf5 runs/lift_cp/best runs/lift_cp/checkpoints/step_001000

For ``--windows`` windows of the ``mask/valid`` demos (seeded), each student's CP-1 chunk from
noise ``z`` is compared with the teacher's DDIM-16 chunk from the same ``z`` (the trajectory the
student was distilled to shortcut): the mean position distance over the chunk (cm) and the share
of steps whose gripper command has the same sign. For the gripper alone: its sign changes within a
chunk (a chunk that flips it more than once chatters), the share of steps whose command is under 0.5
in size (undecided between open, -1, and closed, +1), and the sign agreement with the teacher on the
windows where the demonstrator's own command changes (the grasp and the release). Each policy's chunk is also compared with the
demonstrator's actions of the window (position, cm), the teacher's included, and each is drawn
from ``--spread-noises`` initial noises in all: the spread is the root of the position variance
across them (summed over x, y, z; cm), at the chunk's first action and averaged over the chunk. A
student that shortcuts its teacher spreads as little; one that passes on the noise spreads more. ``warm start`` is the
untrained student (the teacher's single DDIM jump from level 90); ``teacher DDIM-16, unclipped`` is
the teacher sampled without clipping its clean estimates to [-1, 1], the ODE the students are
distilled along (``ConsistencyPolicy.teacher_solve``), so its distance to the teacher says what
the clipping the students are not taught changes.

``--levels 90 60 30`` adds a table of each student's single jumps, level by level
(:meth:`ConsistencyPolicy.level_probe`): from the held-out demonstrated chunk noised to the level
(pure noise at the top), the student's jump to clean against the teacher's ODE from the same input,
and each against the demonstration (cm). CP-3's jumps start at 90, 60 and 30, so this says which of
them a chained sampling's error comes from.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("students", nargs="*", type=Path, help="consistency checkpoints to compare")
    parser.add_argument("--teacher", type=Path, required=True)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--windows", type=int, default=256)
    parser.add_argument("--steps", type=int, default=1, help="the students' jumps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--spread-noises", type=int, default=4, help="initial noises per window for the spread")
    parser.add_argument("--levels", type=int, nargs="*", default=[],
                        help="levels for the per-level jump table (e.g. 90 60 30: CP-3's start levels)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None, help="folder for rows.jsonl (one row per policy) and config.json")
    args = parser.parse_args()
    if args.spread_noises < 2:
        parser.error(f"--spread-noises must be >= 2 (a spread needs two draws), got {args.spread_noises}")
    torch.set_num_threads(args.threads)

    from sahorizon.data.dataset import SequenceDataset
    from sahorizon.policies import ConsistencyPolicy, DiffusionPolicy, load_policy
    from sahorizon.training.consistency import load_teacher
    from sahorizon.training.policy import demo_task

    teacher = load_teacher(args.teacher)
    c = teacher.config
    task = demo_task(args.data, c.obs_keys)
    valid = SequenceDataset(args.data, task=task, obs_keys=c.obs_keys, obs_horizon=c.obs_horizon,
                            pred_horizon=c.pred_horizon, split="valid", rot6d=False)  # env actions, for the demo distance
    g = torch.Generator().manual_seed(args.seed)
    idx = torch.randint(len(valid), (args.windows,), generator=g)
    batch = valid.batch(idx)
    demo = np.asarray(batch["action"], dtype=np.float64)  # (N, T_H, 7)

    def sample(policy, seed: int = args.seed, **kw) -> np.ndarray:
        return policy.predict_chunk(batch["obs"], torch.Generator().manual_seed(seed), **kw).double().numpy()

    def spread(policy, first: np.ndarray, **kw) -> tuple[float, float]:
        draws = np.stack([first] + [sample(policy, args.seed + 1 + i, **kw) for i in range(args.spread_noises - 1)])
        std = np.sqrt(draws[..., :3].var(axis=0).sum(axis=-1)) * 100  # (N, T_H) cm
        return float(std[:, 0].mean()), float(std.mean())

    reference = sample(teacher)  # DDIM-16 from the same first draw of noise as the students
    print(f"{task}: {args.windows} held-out windows of {args.data}, seed {args.seed}; students at {args.steps} jump(s)")
    demo_closed = demo[..., 6] > 0
    deciding = (demo_closed[:, 1:] != demo_closed[:, :-1]).any(axis=1)  # (N,) the demo's gripper changes in the window
    print(f"{int(deciding.sum())} of the windows hold a gripper change of the demo (grasp or release)")
    print("| policy | to DDIM-16, position (cm) | gripper sign agrees | to the demo, position (cm) "
          "| spread, first action / chunk (cm) | gripper flips per chunk | gripper undecided (abs < 0.5) "
          "| gripper agrees where the demo changes it |")
    print("|---|---|---|---|---|---|---|---|")

    rows = []

    def row(name: str, policy, **kw) -> None:
        chunk = reference if policy is teacher else sample(policy, **kw)
        to_teacher = float(np.linalg.norm(chunk[..., :3] - reference[..., :3], axis=-1).mean() * 100)
        grip = float((np.sign(chunk[..., 6]) == np.sign(reference[..., 6])).mean())
        to_demo = float(np.linalg.norm(chunk[..., :3] - demo[..., :3], axis=-1).mean() * 100)
        first, whole = spread(policy, chunk, **kw)
        closed = chunk[..., 6] > 0  # (N, T_H)
        flips = float((closed[:, 1:] != closed[:, :-1]).sum(axis=1).mean())
        undecided = float((np.abs(chunk[..., 6]) < 0.5).mean())
        decide = float((np.sign(chunk[deciding, :, 6]) == np.sign(reference[deciding, :, 6])).mean())
        rows.append({"policy": name, "to_teacher_cm": to_teacher, "gripper_agrees": grip, "to_demo_cm": to_demo,
                     "spread_first_cm": first, "spread_chunk_cm": whole, "gripper_flips_per_chunk": flips,
                     "gripper_undecided": undecided, "gripper_agrees_deciding": decide,
                     "deciding_windows": int(deciding.sum())})
        print(f"| {name} | {to_teacher:.2f} | {grip:.1%} | {to_demo:.2f} | {first:.2f} / {whole:.2f} "
              f"| {flips:.2f} | {undecided:.1%} | {decide:.1%} |")

    row(f"teacher DDIM-16 ({args.teacher})", teacher)
    if c.clip_sample:  # the ODE the students are distilled along (teacher_solve) does not clip x̂0
        unclipped = DiffusionPolicy(replace(c, clip_sample=False), teacher.normalizer)
        unclipped.load_state_dict(teacher.state_dict())
        row("teacher DDIM-16, unclipped", unclipped.eval())
    warm = "v" if c.prediction_type == "v_prediction" else "epsilon"  # the read that starts as the teacher's jump
    row("warm start", ConsistencyPolicy.from_teacher(teacher, output=warm), num_inference_steps=args.steps)
    for path in args.students:
        row(str(path), load_policy(path), num_inference_steps=args.steps)
    if args.levels:
        print("\n| policy | level | jump to the teacher's ODE (cm) | jump to the demo (cm) | ODE to the demo (cm) |")
        print("|---|---|---|---|---|")
        trained = SequenceDataset(args.data, task=task, obs_keys=c.obs_keys, obs_horizon=c.obs_horizon,
                                  pred_horizon=c.pred_horizon, split="valid", rot6d=c.rot6d).batch(idx)  # as trained
        for path in args.students:
            student = load_policy(path)
            for level in args.levels:
                jumped, solved = (a.double().numpy() for a in student.level_probe(
                    trained, teacher, level, torch.Generator().manual_seed(args.seed)))
                cm = {name: float(np.linalg.norm(a[..., :3] - b[..., :3], axis=-1).mean() * 100)
                      for name, (a, b) in {"jump_to_ode_cm": (jumped, solved), "jump_to_demo_cm": (jumped, demo),
                                           "ode_to_demo_cm": (solved, demo)}.items()}
                rows.append({"policy": str(path), "level": level, **cm})
                print(f"| {path} | {level} | {cm['jump_to_ode_cm']:.2f} | {cm['jump_to_demo_cm']:.2f} "
                      f"| {cm['ode_to_demo_cm']:.2f} |")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "rows.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        settings = {k: ([str(p) for p in v] if isinstance(v, list) else str(v) if isinstance(v, Path) else v)
                    for k, v in vars(args).items()}
        (args.out / "config.json").write_text(json.dumps(settings, indent=1) + "\n")


if __name__ == "__main__":
    main()
