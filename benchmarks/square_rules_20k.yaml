# Issue K: Square's rules with the chosen policy, artifacts/square_policy_20k (full_th32 trained for 20,000 steps:
# the CPU-default UNet 64,128,256, T_H 32, batch 128, best at step 16,000, float16; 0.70 in float32 on the 50 test
# seeds at fixed T_a 32, README "Square's training recipe"). As square_rules_full.yaml in all else: its chunk holds
# 32 actions, so the paper's T_avg 32 (half of T_H 64) becomes T_avg 16; fixed 16 vs SA at T_avg 16 vs random at
# T_avg 16, plus fixed 32 (the whole chunk), paired on the same test seeds, undisturbed and with the nut jumping
# 4 cm; the forecaster is artifacts/square_forecaster32. Its own folder, so no rows mix with another policy's.
#   .venv/bin/sahorizon benchmark --config benchmarks/square_rules_20k.yaml
#   .venv/bin/sahorizon report results/square_rules_20k
name: square_rules_20k
out: ../results/square_rules_20k
target_avg_horizon: 16
episodes: 100
seed_start: 100000
# as square_rules: bisection on 20 seeds, confirmed on 140 more, tolerance 0.25; a cell off T_avg +- 0.5 on the
# test seeds is recalibrated once on 160 more calibration seeds
calibration: {episodes: 20, confirm_episodes: 140, seed_start: 300000, tolerance: 0.25, off_target_episodes: 160}
rules: [fixed, sa, random]
pareto: {exec_horizons: [32]}
workers: 1
threads: 1
disturbances:
  none: {kind: none}
  jumping: {kind: jumping, trigger_distance: 0.06, magnitude: 0.04}
tasks:
  square:
    checkpoints: [../artifacts/square_policy_20k]
    forecaster: ../artifacts/square_forecaster32
