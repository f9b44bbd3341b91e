"""Two label sets on the same demonstrations (issue J: state SA against SA in a VAE latent).

    .venv/bin/python benchmarks/label_compare.py --data data/lift_images.hdf5 \\
        --labels state=data/lift.sa.hdf5 --labels latent=data/lift_latent.sa.hdf5 \\
        --out results/lift_latent_labels --plot-demo demo_0
    .venv/bin/python benchmarks/label_compare.py --figure results/lift_latent_labels   # redraw from the rows

For every demo of ``--data`` that both label files hold (``sahorizon attention label`` writes them):
the Spearman rank correlation of the two sets, pooled over all steps and per demo, and each set's
mean SA within ``--radius`` steps of the grasp (the gripper command closing) over its mean
elsewhere; the same again over the file's ``mask/valid`` demos alone (the score models' held-out
demos), when it has that mask. Rows go to ``OUT/results.jsonl`` (a summary row for all demos, one
for the held-out ones, one row per demo, and a trace row per ``--plot-demo`` holding both sets along
that demo), with the command's settings in
``OUT/config.json``; the figure ``docs/<OUT name>_<demo>.png`` is drawn from the trace rows.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def figure_path(folder: Path, demo: str) -> Path:
    return ROOT / "docs" / f"{folder.name}_{demo}.png"


def draw(folder: Path) -> list[Path]:
    """Every trace row of ``folder/results.jsonl`` as a figure."""
    from sahorizon.attention.plot import plot_label_traces

    drawn = []
    for line in (folder / "results.jsonl").read_text().splitlines():
        row = json.loads(line)
        if row.get("kind") == "trace":
            labels = {name: np.asarray(v) for name, v in row["labels"].items()}
            drawn.append(plot_label_traces(row["demo"], labels, np.asarray(row["gripper"]),
                                           figure_path(folder, row["demo"]),
                                           title=f"{row['data']} {row['demo']}: " + " vs ".join(labels) + " SA"))
    return drawn


def parse_sets(items: list[str]) -> dict[str, Path]:
    sets = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            sys.exit(f"--labels wants NAME=FILE, got {item!r}")
        sets[name] = Path(path)
    if len(sets) < 2:
        sys.exit(f"give two label sets (--labels NAME=FILE twice), got {len(sets)}")
    return sets


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, help="the demonstrations both label files label (robomimic layout)")
    ap.add_argument("--labels", action="append", default=[], metavar="NAME=FILE", help="a label set (give two or more)")
    ap.add_argument("--out", type=Path, help="results folder (results/<name>)")
    ap.add_argument("--radius", type=int, default=8, help="steps either side of the grasp that count as near it")
    ap.add_argument("--plot-demo", action="append", default=[], help="demo to store along its steps and plot")
    ap.add_argument("--figure", type=Path, help="only redraw the figures of this results folder from its rows")
    args = ap.parse_args()
    if args.figure is not None:
        for path in draw(args.figure):
            print(path.relative_to(ROOT))
        return
    if args.data is None or args.out is None:
        ap.error("--data and --out are needed (or --figure FOLDER)")
    sets = parse_sets(args.labels)

    from sahorizon.attention.diagnose import label_agreement
    from sahorizon.attention.labels import read_labels
    from sahorizon.data.hdf5 import DemoFile

    try:
        labels = {name: read_labels(path) for name, path in sets.items()}
        common = sorted(set.intersection(*(set(v) for v in labels.values())), key=lambda d: int(d.split("_")[-1]))
        with DemoFile(args.data, obs_keys=()) as f:
            actions = {d: f.load(d).actions for d in common}
            held_out = [d for d in f.split("valid") if d in actions] if "valid" in f.mask_names else []
    except (OSError, KeyError, ValueError) as e:
        sys.exit(f"label_compare: {e}")
    if not common:
        sys.exit(f"label_compare: the label files {', '.join(map(str, sets.values()))} share no demo")
    for demo in args.plot_demo:
        if demo not in actions:
            sys.exit(f"label_compare: --plot-demo {demo} is not among the {len(common)} labelled demos")
    summary, rows = label_agreement(labels, actions, radius=args.radius)
    summary.update(data=args.data.name, labels={n: p.name for n, p in sets.items()})
    summaries = [summary]
    if held_out:
        valid, _ = label_agreement(labels, {d: actions[d] for d in held_out}, radius=args.radius)
        summaries.append({**valid, "kind": "summary_valid", "data": args.data.name})
    traces = [{"kind": "trace", "data": args.data.name, "demo": d,
               "labels": {n: labels[n][d].round(6).tolist() for n in sets},
               "gripper": actions[d][:, -1].round(3).tolist()} for d in args.plot_demo]
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "results.jsonl", "w") as fh:
        for row in [*summaries, *rows, *traces]:
            fh.write(json.dumps(row) + "\n")
    (args.out / "config.json").write_text(json.dumps(
        {"command": "benchmarks/label_compare.py", "data": str(args.data), "labels": {n: str(p) for n, p in sets.items()},
         "radius": args.radius, "plot_demo": args.plot_demo}, indent=1) + "\n")
    for row in summaries:
        for key, value in row.items():
            print(f"{key}: {value:.3f}" if isinstance(value, float) else f"{key}: {value}")
    for path in draw(args.out):
        print(f"figure: {path.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
