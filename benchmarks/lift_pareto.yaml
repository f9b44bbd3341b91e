# Success vs samplings per episode on Lift with the moving and the jumping object (the Pareto view of issue D):
# fixed T_a in {4, 8, 16, 24} against SA at T_avg in {8, 16, 24}; 20 test episodes per point.
#   .venv/bin/sahorizon benchmark --config benchmarks/lift_pareto.yaml
name: lift_pareto
out: ../results/lift_pareto
target_avg_horizon: 16
episodes: 20
seed_start: 100000
calibration: {episodes: 6, seed_start: 300000, tolerance: 0.5}
rules: [fixed, sa]
pareto: {exec_horizons: [4, 8, 24], target_avg_horizons: [8, 24]}
workers: 1
threads: 1
disturbances:
  moving: {kind: moving, trigger_distance: 0.06, speed: 0.05}
  jumping: {kind: jumping, trigger_distance: 0.06, magnitude: 0.06}
tasks:
  lift:
    forecaster: ../runs/lift_forecaster
    checkpoints: [../runs/lift_ddim_lr5e-4_s0/best]
