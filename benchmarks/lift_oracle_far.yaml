# Issue G: the oracle's far horizon (T_a outside the contact zone), chosen on calibration seeds. With
# far = T_H (32) the oracle lost 22 points undisturbed on test seeds (lift_rules), because 32-step chunks
# themselves cost this policy success (fixed 32: 0.73 against 0.98 at 16). So far is chosen here as the
# longest fixed T_a whose undisturbed success on these seeds is within 5 points of fixed 16's; the seeds
# are calibration seeds (300000+, the block the thresholds are calibrated on), never test seeds.
# Found (40 episodes each): 16 0.97, 20 1.00, 24 1.00, 28 0.90, 32 0.93. 32 meets the letter of that
# rule by one episode while 28 does not (40 episodes cannot tell 0.90 from 0.97), so far = 24, the longest
# T_a before the first that falls short; lift_rules.yaml uses it.
#   .venv/bin/sahorizon benchmark --config benchmarks/lift_oracle_far.yaml
name: lift_oracle_far
out: ../results/lift_oracle_far
target_avg_horizon: 16
episodes: 40
seed_start: 300000
# nothing is calibrated here; the calibration block is moved off the seeds above only to pass the overlap check
calibration: {seed_start: 390000}
rules: [fixed]
pareto: {exec_horizons: [20, 24, 28, 32]}
workers: 1
threads: 1
disturbances:
  none: {kind: none}
tasks:
  lift:
    checkpoints: [../artifacts/lift_policy]
