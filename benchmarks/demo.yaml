# `make demo`: fixed vs SA on Lift with the moving-object disturbance, at small scale.
# The policy ships in artifacts/ (see benchmarks/export_half.py for the command that made it);
# the score model and forecaster are trained by `make demo` itself, on runs/demo/lift.hdf5.
name: demo
out: ../runs/demo/bench
target_avg_horizon: 16
episodes: 20
seed_start: 100000
calibration: {episodes: 6, seed_start: 300000, tolerance: 0.5}
rules: [fixed, sa]
workers: 2
threads: 1
disturbances:
  moving: {kind: moving, trigger_distance: 0.06, speed: 0.05}
tasks:
  lift:
    forecaster: ../runs/demo/forecaster
    checkpoints: [../artifacts/lift_policy]
