# Issue K: fixed T_a 32 vs SA at T_avg 32 vs random at T_avg 32 on Square (T_H 64), DDIM-16, paired on the same
# test seeds, undisturbed and with the nut jumping. Shipped models only, so the run resumes from the committed
# rows on any machine: policy artifacts/square_policy (the 20,000-step half-width run's best, float16),
# forecaster artifacts/square_forecaster (labels from the dataset's actions); README says how each was made.
#   .venv/bin/sahorizon benchmark --config benchmarks/square_rules.yaml
#   .venv/bin/sahorizon report results/square_rules   # the table and each rule's paired difference from fixed 32
# Disturbance strength chosen on calibration seeds 300000-300029 (square_strength.yaml, fixed 32): undisturbed
# 0.37; moving 5 / 10 cm/s 0.30 / 0.30; jumping 2 / 4 cm 0.37 / 0.23. Jumping 4 cm costs the most (14 points);
# none reaches the 20-40 points chosen on Lift and Can, because this policy succeeds only about a third of
# the time undisturbed.
name: square_rules
out: ../results/square_rules
target_avg_horizon: 32
episodes: 100
seed_start: 100000
# as can_rules: bisection on 20 seeds, confirmed on 140 more, tolerance 0.25; a cell off T_avg +- 0.5 on the
# test seeds is recalibrated once on 160 more calibration seeds
calibration: {episodes: 20, confirm_episodes: 140, seed_start: 300000, tolerance: 0.25, off_target_episodes: 160}
rules: [fixed, sa, random]
workers: 1
threads: 1
disturbances:
  none: {kind: none}
  jumping: {kind: jumping, trigger_distance: 0.06, magnitude: 0.04}
tasks:
  square:
    checkpoints: [../artifacts/square_policy]
    forecaster: ../artifacts/square_forecaster
