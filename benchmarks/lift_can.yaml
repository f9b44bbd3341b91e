# The README's closed-loop table (issue D): state observations, DDIM-16, T_H 32, T_avg 16.
#   .venv/bin/sahorizon benchmark --config benchmarks/lift_can.yaml [--task lift]
# Checkpoints: the best of each training seed (`sahorizon train policy ... --seed S --eval-every ...`).
# Forecasters: trained on the estimator's labels (the paper's SA, variant (a)).
name: lift_can_state_ddim
out: ../results/lift_can
target_avg_horizon: 16
episodes: 50
seed_start: 100000          # test seeds; calibration uses 300000+ (disjoint)
calibration: {episodes: 10, seed_start: 300000, tolerance: 0.5}
protocol: global
rules: [fixed, sa, random]
gamma: 0.5
t_min: 1
workers: 1
threads: 1
disturbances:
  none: {kind: none}
  moving: {kind: moving, trigger_distance: 0.06, speed: 0.05}
  jumping: {kind: jumping, trigger_distance: 0.06, magnitude: 0.06}
tasks:
  lift:
    forecaster: ../runs/lift_forecaster
    checkpoints: [../runs/lift_ddim_lr5e-4_s0/best, ../runs/lift_ddim_lr5e-4_s1/best]
  can:
    forecaster: ../runs/can_forecaster
    checkpoints: [../runs/can_ddim_lr5e-4_s0/best, ../runs/can_ddim_lr5e-4_s1/best]
