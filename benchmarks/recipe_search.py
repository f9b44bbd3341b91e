"""Training settings measured one after another on the selection seeds (issue K: a Square recipe).

    .venv/bin/python benchmarks/recipe_search.py --data data/square.hdf5 --runs runs/square_recipe \\
        --out results/square_recipe --steps 3000 \\
        --setting base= --setting th32="--pred-horizon 32" --setting lr1e-3="--lr 1e-3"

Each ``--setting NAME=ARGS`` is one ``sahorizon train policy`` run in ``RUNS/NAME`` from the same
seed, with the shared ``--steps``, selection rollouts every ``--eval-every`` steps on
``--eval-episodes`` selection seeds (200000+, never the test seeds) and ARGS added (an empty ARGS is
the defaults). Runs go one at a time, one torch thread each. A run stopped by Ctrl-C or SIGTERM
keeps its state, and re-running the same command resumes it; a finished run is not trained again.
After each run, ``OUT/rows.jsonl`` gets one row per setting: its arguments, the shared settings it
ran with, every selection result (step, success rate), the best, and the wall time of training and
selection rollouts from the run's log (its ``steps_per_s`` rows). Rows of settings that this
command does not name are kept (a later command adds settings beside the earlier ones' rows, even
when their runs are gone, and rows that another command wrote while this one trained), and
``OUT/config.json`` lists every command's settings. Only selection
seeds choose a recipe; test success is measured afterwards on the chosen one alone.
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import signal
import subprocess
import sys
from pathlib import Path


SHARED = ("data", "steps", "eval_every", "eval_episodes", "seed")  # what every setting of one command shares


def run_row(name: str, extra: list[str], run: Path) -> dict:
    """The row of a finished (or partly finished) run, read from its log."""
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()] if (run / "log.jsonl").exists() else []
    selection = [{"step": r["step"], "success_rate": r["selection_success"]} for r in log if "selection_success" in r]
    rates = [r for r in log if "steps_per_s" in r]
    seconds = sum(50 / r["steps_per_s"] for r in rates if r["steps_per_s"] > 0)  # log rows every 50 steps
    best = max(selection, key=lambda r: (r["success_rate"], r["step"]), default=None)
    return {"setting": name, "args": extra, "selection": selection, "best": best,
            "train_seconds": round(seconds), "finished": (run / "final").exists()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--runs", type=Path, required=True, help="folder of the runs, one per setting")
    parser.add_argument("--out", type=Path, required=True, help="folder for rows.jsonl and config.json")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--eval-every", type=int, default=500)
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--setting", action="append", required=True, metavar="NAME=ARGS",
                        help="a run's name and its extra `train policy` arguments (repeatable)")
    args = parser.parse_args()

    settings = []
    for item in args.setting:
        name, sep, extra = item.partition("=")
        if not sep or not name or "/" in name:
            parser.error(f"--setting {item!r}: expected NAME=ARGS (ARGS may be empty)")
        settings.append((name, shlex.split(extra)))
    sahorizon = shutil.which("sahorizon", path=str(Path(sys.executable).parent)) or "sahorizon"
    args.out.mkdir(parents=True, exist_ok=True)
    command = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    config_path, rows_path = args.out / "config.json", args.out / "rows.jsonl"
    config = json.loads(config_path.read_text()) if config_path.exists() else {"commands": []}
    if "commands" not in config:  # the one-command form of before
        config = {"commands": [config]}
    if command not in config["commands"]:
        config["commands"].append(command)
    config_path.write_text(json.dumps(config, indent=1) + "\n")
    named = {name for name, _ in settings}
    rows = []
    for name, extra in settings:
        run = args.runs / name
        code = 0
        if not (run / "final").exists():
            cmd = [sahorizon, "train", "policy", "--data", str(args.data), "--out", str(run), "--seed", str(args.seed),
                   "--steps", str(args.steps), "--eval-every", str(args.eval_every), "--eval-episodes",
                   str(args.eval_episodes), "--threads", "1", *extra, *(["--resume"] if (run / "state").exists() else [])]
            print(" ".join(cmd), flush=True)
            child = subprocess.Popen(cmd)
            # a SIGTERM to this script stops the run as Ctrl-C does (its state saved), then this script
            signal.signal(signal.SIGTERM, lambda signum, frame: child.send_signal(signal.SIGTERM))
            code = child.wait()
        rows.append({**run_row(name, extra, run), **{k: command[k] for k in SHARED}})
        # read again now: another command may have added its settings' rows while this one trained
        earlier = [json.loads(line) for line in rows_path.read_text().splitlines()] if rows_path.exists() else []
        kept = [r for r in earlier if r["setting"] not in named]
        rows_path.write_text("".join(json.dumps(r) + "\n" for r in kept + rows))
        if code != 0:
            sys.exit(code)  # stopped (130) or failed: re-run the command to resume
        print(json.dumps(rows[-1]), flush=True)


if __name__ == "__main__":
    main()
