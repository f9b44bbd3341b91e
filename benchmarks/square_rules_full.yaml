# Issue K: Square's rules with the full-width policy (artifacts/square_policy_full: the CPU-default UNet 64,128,256,
# T_H 32, 10,000 steps, float16; 0.56 on the 50 test seeds at fixed T_a 32, README "Square's training recipe").
# Its chunk holds 32 actions, so the paper's T_avg 32 (half of T_H 64) becomes T_avg 16 (half of T_H 32): fixed 16
# vs SA at T_avg 16 vs random at T_avg 16, plus fixed 32 (the whole chunk, the recipe's own setting), paired on the
# same test seeds, undisturbed and with the nut jumping 4 cm (square_strength.yaml's choice, made with the older
# half-width policy). The SA forecaster is artifacts/square_forecaster32: the same labels as
# artifacts/square_forecaster, forecast over T_H 32 (README says how it was made). A new folder, so these rows are
# never mixed with square_rules.yaml's (the half-width T_H 64 policy at T_avg 32).
#   .venv/bin/sahorizon benchmark --config benchmarks/square_rules_full.yaml
#   .venv/bin/sahorizon report results/square_rules_full
name: square_rules_full
out: ../results/square_rules_full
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
    checkpoints: [../artifacts/square_policy_full]
    forecaster: ../artifacts/square_forecaster32
