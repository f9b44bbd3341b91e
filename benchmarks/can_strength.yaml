# Issue G: Can's disturbance strengths, chosen on calibration seeds (300000+, never test seeds) so that
# fixed T_a 16 loses 20-40 points to each (Lift's defaults, 5 cm/s and 6 cm, barely hurt Can in issue D).
# Every disturbance shares the 30 seeds, so each setting's loss is paired against "none".
#   .venv/bin/sahorizon benchmark --config benchmarks/can_strength.yaml
name: can_strength
out: ../results/can_strength
target_avg_horizon: 16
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
  moving_15: {kind: moving, trigger_distance: 0.06, speed: 0.15}
  # first grid: 6, 10, 14 cm; 6 cm already cost 60 points, so 14 was dropped (never run) for 2 and 4 cm
  jumping_02: {kind: jumping, trigger_distance: 0.06, magnitude: 0.02}
  jumping_04: {kind: jumping, trigger_distance: 0.06, magnitude: 0.04}
  jumping_06: {kind: jumping, trigger_distance: 0.06, magnitude: 0.06}
  jumping_10: {kind: jumping, trigger_distance: 0.06, magnitude: 0.10}
tasks:
  can:
    checkpoints: [../artifacts/can_policy]
