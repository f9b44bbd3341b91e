"""Issue M's check: a policy trained on a delta-action file after ``sahorizon data to-absolute``
against one trained on our absolute file, on the same test seeds (paired).

    .venv/bin/python benchmarks/delta_comparison.py --converted data/lift_delta_abs.hdf5 \\
        --first results/lift_from_delta/absolute.jsonl --second results/lift_from_delta/converted.jsonl \\
        --out results/lift_from_delta

Reads two ``sahorizon eval`` result files (one row per test seed) and prints each policy's success
with its 95 % Wilson interval, the paired difference (second − first) with Newcombe's interval and
the exact McNemar p-value, over the seeds both hold. With ``--converted`` it also writes
``OUT/conversion.jsonl``: per demo of the converted file, the replay check ``to-absolute`` stored
(median and max position error in mm, max rotation error in degrees, whether the replay succeeded).
``OUT/summary.json`` gets the printed numbers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import h5py

from sahorizon.evaluation.stats import mcnemar_exact, pair, paired_interval, wilson_interval


def outcomes(path: Path) -> dict[int, bool]:
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return {int(r["seed"]): bool(r["success"]) for r in rows if "seed" in r and "success" in r}


def conversion_rows(path: Path) -> list[dict]:
    with h5py.File(path, "r") as f:
        return [{"demo": name, **json.loads(f["data"][name].attrs["to_absolute"])}
                for name in sorted(f["data"], key=lambda n: int(n.split("_")[1])) if "to_absolute" in f["data"][name].attrs]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--first", type=Path, required=True, help="eval rows of the policy trained on our absolute file")
    ap.add_argument("--second", type=Path, required=True, help="eval rows of the policy trained on the converted file")
    ap.add_argument("--converted", type=Path, help="the to-absolute output (its per-demo replay check)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    first, second = outcomes(args.first), outcomes(args.second)
    counts = pair(second, first)
    seeds = sorted(first.keys() & second.keys())
    summary = {"seeds": [seeds[0], seeds[-1]] if seeds else [], "episodes": counts.n}
    for name, rows in (("first", first), ("second", second)):
        wins = sum(rows[s] for s in seeds)
        lo, hi = wilson_interval(wins, len(seeds))
        summary[name] = {"file": str(getattr(args, name)), "successes": wins, "rate": wins / len(seeds),
                         "interval": [lo, hi]}
        print(f"{name:6s} {getattr(args, name)}: {wins}/{len(seeds)} = {wins / len(seeds):.2f} [{lo:.2f}, {hi:.2f}]")
    lo, hi = paired_interval(counts)
    summary["difference"] = {"value": counts.difference, "interval": [lo, hi], "mcnemar_p": mcnemar_exact(counts),
                             "only_second": counts.b, "only_first": counts.c}
    print(f"second - first: {counts.difference:+.2f} [{lo:+.2f}, {hi:+.2f}] (paired, {counts.n} seeds; "
          f"{counts.b} won only by second, {counts.c} only by first; McNemar p = {mcnemar_exact(counts):.2f})")
    if args.converted:
        rows = conversion_rows(args.converted)
        with (args.out / "conversion.jsonl").open("w") as f:
            for row in rows:
                f.write(json.dumps(row) + "\n")
        worst = max(r["position_mm_max"] for r in rows)
        summary["conversion"] = {"demos": len(rows), "worst_position_mm": worst,
                                 "worst_rotation_deg": max(r["rotation_deg_max"] for r in rows),
                                 "replay_success": sum(r["replay_success"] for r in rows) / len(rows)}
        print(f"conversion: {len(rows)} demos, worst step {worst:.2f} mm, "
              f"{summary['conversion']['worst_rotation_deg']:.3f} deg; replays succeed "
              f"{summary['conversion']['replay_success']:.0%}")
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main()
