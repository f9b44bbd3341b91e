"""One process against two data-parallel ones at the same global batch: the loss curves (issue L).

    .venv/bin/python benchmarks/ddp_curve.py --data data/lift.hdf5 --out results/ddp_curve

Trains the same policy run (``sahorizon train policy``, ``--steps`` at ``--batch-size``, no
selection rollouts) twice from the same seed: once in one process, once as ``torchrun
--nproc-per-node 2`` (each process ``batch_size / 2`` of every batch, gradients averaged), one
torch thread per process. The two runs draw different samples (module docstring of
``sahorizon.training.distributed``), so the curves agree within noise, not exactly; the noise is
measured as the spread between two single-process runs of different seeds. Rows: the training
log's loss every 50 steps per run (``rows.jsonl``), and the summary (``config.json``): mean loss
over the last ``--tail`` steps of each run, and the wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent


def train(name: str, args: argparse.Namespace, seed: int, processes: int, root: Path) -> tuple[list[dict], float]:
    out = root / name
    cmd = ["train", "policy", "--data", str(args.data), "--out", str(out), "--seed", str(seed), "--steps",
           str(args.steps), "--batch-size", str(args.batch_size), "--eval-every", "0", "--threads", "1"]
    sahorizon = shutil.which("sahorizon", path=str(BIN)) or "sahorizon"
    if processes > 1:
        torchrun = shutil.which("torchrun", path=str(BIN)) or "torchrun"
        cmd = [torchrun, "--nnodes=1", f"--nproc-per-node={processes}", "--master-addr=127.0.0.1",
               "--master-port=29517", "--no-python", sahorizon, *cmd]
    else:
        cmd = [sahorizon, *cmd]
    start = time.perf_counter()
    subprocess.run(cmd, check=True, env={**os.environ, "OMP_NUM_THREADS": "1"}, stdout=subprocess.DEVNULL)
    seconds = time.perf_counter() - start
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    return [{"run": name, "seed": seed, "processes": processes, "step": r["step"], "loss": r["loss"]}
            for r in log if "loss" in r and "step" in r], seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=Path("data/lift.hdf5"))
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--tail", type=int, default=200, help="steps at the end whose mean loss is compared")
    parser.add_argument("--out", type=Path, default=None, help="folder for rows.jsonl and config.json")
    args = parser.parse_args()

    rows, summary = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, seed, processes in (("one_s0", 0, 1), ("two_s0", 0, 2), ("one_s1", 1, 1)):
            got, seconds = train(name, args, seed, processes, Path(tmp))
            rows += got
            tail = [r["loss"] for r in got if r["step"] > args.steps - args.tail]
            summary[name] = {"tail_mean_loss": sum(tail) / len(tail), "seconds": round(seconds, 1)}
            print(name, json.dumps(summary[name]), flush=True)
    gap = summary["two_s0"]["tail_mean_loss"] - summary["one_s0"]["tail_mean_loss"]
    noise = summary["one_s1"]["tail_mean_loss"] - summary["one_s0"]["tail_mean_loss"]
    print(f"two processes - one: {gap:+.4g}; seed 1 - seed 0 (one process): {noise:+.4g}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "rows.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        (args.out / "config.json").write_text(json.dumps({**{k: str(v) if isinstance(v, Path) else v
                                                               for k, v in vars(args).items()},
                                                           "summary": summary, "two_minus_one": gap,
                                                           "seed1_minus_seed0": noise}, indent=1) + "\n")


if __name__ == "__main__":
    main()
