# the config of the last run that wrote these rows, whole where that run was narrowed (paths relative to this folder; `sahorizon benchmark --config` reruns it)
out: .
target_avg_horizon: 16
episodes: 100
seed_start: 100000
rules:
- fixed
- sa
- random
- oracle
- dvac
rule_options:
  oracle:
    radius: 0.1
    lookahead: true
    open_only: true
    far: 32
    plan_gripper: true
  dvac:
    samples: 4
calibration:
  tolerance: 0.25
  max_iterations: 16
  initial_c_att: null
  episodes: 20
  seed_start: 300000
  confirm_episodes: 140
  off_target_episodes: 160
protocol: global
gamma: 0.5
t_min: 1
pareto:
  exec_horizons:
  - 4
  - 8
  - 32
  target_avg_horizons: []
workers: 2
threads: 1
backend: local
max_steps: null
disturbances:
  none:
    kind: none
    trigger_distance: 0.06
    speed: 0.05
    magnitude: 0.06
    seed: 0
  moving:
    kind: moving
    trigger_distance: 0.06
    speed: 0.1
    magnitude: 0.06
    seed: 0
  jumping:
    kind: jumping
    trigger_distance: 0.06
    speed: 0.05
    magnitude: 0.02
    seed: 0
coherence:
  none:
    mode: none
    steps: 4
    samples: 4
    until: 1.0
tasks:
  can:
    checkpoints:
    - ../../artifacts/can_cp_v
    forecaster: ../../artifacts/can_forecaster_l1
    sampler: cp
    num_inference_steps: 1
