"""Copy a consistency student's checkpoint with its sampling noise scaled (``noise_scale``; 1 is CP's).

Issue H: across Can's consistency students, closed-loop success followed how much the first action
spreads across initial noises, and a tempered draw narrows that spread (README "Consistency Policy":
Can's v student at s = 0, chosen on selection seeds). The copy keeps the weights and changes one
field of ``config.json``, so ``eval``, ``calibrate`` and ``benchmark`` sample it unchanged:

    .venv/bin/python benchmarks/tempered_copy.py artifacts/can_cp_v runs/can_cp_v_noise0 --noise-scale 0

``--noise-scale 0`` makes sampling deterministic (every jump starts from the zero chunk at its
level), so an ensemble of its chunks (dvac's ``samples``) has no spread. The copy is loaded back
with ``load_policy`` before the command returns.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from sahorizon.policies import ConsistencyPolicy, load_policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", type=Path, help="a consistency student's checkpoint folder")
    ap.add_argument("out", type=Path, help="the new checkpoint folder (must not exist)")
    ap.add_argument("--noise-scale", type=float, required=True, help="the sampling draws' scale, in [0, 1]")
    args = ap.parse_args()
    if args.out.exists():
        sys.exit(f"error: {args.out} exists; choose a new folder")
    try:
        policy = load_policy(args.checkpoint)
    except (OSError, ValueError, KeyError) as exc:
        sys.exit(f"error: {args.checkpoint}: {exc}")
    if not isinstance(policy, ConsistencyPolicy):
        sys.exit(f"error: {args.checkpoint} is a {type(policy).__name__}, not a consistency student")
    stored = json.loads((args.checkpoint / "config.json").read_text())
    stored["config"]["noise_scale"] = args.noise_scale
    try:
        type(policy.config).from_dict(stored["config"])  # validates the value before anything is written
    except ValueError as exc:
        sys.exit(f"error: --noise-scale {args.noise_scale}: {exc}")
    # written whole beside OUT and renamed onto it: a killed copy never leaves OUT with the old scale
    partial = args.out.with_name(f".{args.out.name}.partial")
    shutil.rmtree(partial, ignore_errors=True)
    shutil.copytree(args.checkpoint, partial)
    (partial / "config.json").write_text(json.dumps(stored, indent=2) + "\n")
    partial.rename(args.out)
    copy = load_policy(args.out)
    print(f"{args.out}: noise_scale {copy.config.noise_scale} (weights of {args.checkpoint})")


if __name__ == "__main__":
    main()
