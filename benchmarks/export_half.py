"""Write a float16 copy of a policy checkpoint or a frame VAE (half the size; loading casts back to float32).

The demo's shipped policy (``artifacts/lift_policy``) was made so, from the README's Lift run:

    .venv/bin/sahorizon collect --task lift --episodes 200 --out data/lift.hdf5 --workers 2
    .venv/bin/sahorizon train policy --data data/lift.hdf5 --out runs/lift_ddim_lr5e-4_s0 --seed 0 \
        --eval-every 500 --threads 1          # best/ = the step-1500 checkpoint (selection 10/10)
    .venv/bin/python benchmarks/export_half.py runs/lift_ddim_lr5e-4_s0/best artifacts/lift_policy

It then checks that the copy's chunks match the original's (same seed) to float16 precision, in
rot6d (the consistency student of ``artifacts/lift_cp`` too, from ``runs/lift_cp/best``). A frame VAE
(``sahorizon train vae``; ``artifacts/lift_vae`` from ``runs/lift_vae``) is checked by its latents of
seeded random frames instead.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from sahorizon.attention.vae import FrameVAE
from sahorizon.data.rotation import actions_to_rot6d
from sahorizon.policies import load_policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("out", type=Path)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    tensors = load_file(str(args.checkpoint / "model.safetensors"))
    # network weights to float16; the normaliser's statistics stay exact
    half = {k: (v.half() if v.dtype == torch.float32 and not k.startswith("normalizer.") else v).contiguous()
            for k, v in tensors.items()}
    save_file(half, str(args.out / "model.safetensors"), metadata={"format": "pt"})
    shutil.copy(args.checkpoint / "config.json", args.out / "config.json")
    size = (args.out / "model.safetensors").stat().st_size / 2**20
    if "vae" in json.loads((args.checkpoint / "config.json").read_text()):
        for name in ("summary.json", "log.jsonl"):  # how it was trained
            if (args.checkpoint / name).exists():
                shutil.copy(args.checkpoint / name, args.out / name)
        a, b = FrameVAE.load(args.checkpoint), FrameVAE.load(args.out)
        rng, px = np.random.default_rng(0), a.config.image_size
        frames = {key: rng.integers(0, 256, (8, px, px, 3), dtype=np.uint8) for key in a.config.keys}  # (N, H, W, 3)
        with torch.no_grad():
            za, zb = a.latent(frames), b.latent(frames)
        print(f"wrote {args.out} ({size:.1f} MiB); max |latent difference| {(za - zb).abs().max():.2e} "
              f"(latent std {za.std():.2f})")
        return
    a, b = load_policy(args.checkpoint), load_policy(args.out)
    obs = {k: np.zeros((1, a.spec.obs_horizon, d), dtype=np.float32) for k, d in dict(a.config.obs_dims).items()}
    rng, px = np.random.default_rng(0), a.spec.image_size
    for camera in a.spec.cameras:  # a vision policy: seeded random frames (B, To, H, W, 3) uint8, one draw per camera
        obs[f"{camera}_image"] = rng.integers(0, 256, (1, a.spec.obs_horizon, px, px, 3), dtype=np.uint8)
    ca = actions_to_rot6d(a.predict_chunk(obs, generator=torch.Generator().manual_seed(0)).numpy())
    cb = actions_to_rot6d(b.predict_chunk(obs, generator=torch.Generator().manual_seed(0)).numpy())
    # compared in rot6d: near a half turn (top-down grasps) an axis-angle flips sign under any rounding
    print(f"wrote {args.out} ({size:.1f} MiB); max |chunk difference| {np.abs(ca - cb).max():.2e} "
          f"(position, rot6d, gripper)")


if __name__ == "__main__":
    main()
