# Issue K: Square's disturbance strengths, chosen on calibration seeds (300000+, never test seeds) as Can's
# were (can_strength.yaml): fixed T_a 32 (T_H 64) with Square's policy artifacts/square_policy, 30 seeds
# shared by every setting, so each setting's loss is paired against "none". The end effector first comes
# within 6 cm of the nut at step 40 of 198 (median of 20 demos, benchmarks/trigger_steps.py), on the way
# to the grasp, so the disturbances move the nut (SquareNut_joint0) as Lift's move the cube.
#   .venv/bin/sahorizon benchmark --config benchmarks/square_strength.yaml
name: square_strength
out: ../results/square_strength
target_avg_horizon: 32
episodes: 30
seed_start: 300000
# nothing is calibrated here; the calibration block is moved off the seeds above only to pass the overlap check
calibration: {seed_start: 390000}
rules: [fixed]
workers: 1
threads: 1
disturbances:
  none: {kind: none}
  moving_05: {kind: moving, trigger_distance: 0.06, speed: 0.05}
  moving_10: {kind: moving, trigger_distance: 0.06, speed: 0.10}
  jumping_02: {kind: jumping, trigger_distance: 0.06, magnitude: 0.02}
  jumping_04: {kind: jumping, trigger_distance: 0.06, magnitude: 0.04}
tasks:
  square:
    checkpoints: [../artifacts/square_policy]
