# Issues G and H: every horizon rule at T_avg 16 on Can with Can's best consistency student, the v student's
# CP-1 (artifacts/can_cp_v: train consistency --output v from the v teacher artifacts/can_policy_v; 0.90 at
# fixed 16 undisturbed against can_cp_rules.yaml's edm student's 0.81; README "Consistency Policy"), paired on
# the same test seeds as can_rules.yaml and can_cp_rules.yaml, with the same disturbances, calibration protocol,
# rule settings and forecaster (the 1-layer artifacts/can_forecaster_l1, 7-8 % of a CP-1 sampling; dvac reads
# an ensemble of 4 CP-1 chunks per sampling). The fixed front first, then the rest:
#   .venv/bin/sahorizon benchmark --config benchmarks/can_cp_v_rules.yaml --rule fixed
#   .venv/bin/sahorizon benchmark --config benchmarks/can_cp_v_rules.yaml
# off_target_episodes: a calibrated cell whose test episodes average a T_a outside 16 +- 0.5 is
# recalibrated once on 160 more calibration seeds and run again (issue G: recalibrated, not reported).
name: can_cp_v_rules
out: ../results/can_cp_v_rules
target_avg_horizon: 16
episodes: 100
seed_start: 100000
calibration: {episodes: 20, confirm_episodes: 140, seed_start: 300000, tolerance: 0.25, off_target_episodes: 160}
rules: [fixed, sa, random, oracle, dvac]
rule_options:
  oracle: {radius: 0.10, lookahead: true, open_only: true, far: 32, plan_gripper: true}
  dvac: {samples: 4}
pareto: {exec_horizons: [4, 8, 32]}
workers: 1
threads: 1
disturbances:
  none: {kind: none}
  moving: {kind: moving, trigger_distance: 0.06, speed: 0.10}
  jumping: {kind: jumping, trigger_distance: 0.06, magnitude: 0.02}
tasks:
  can:
    checkpoints: [../artifacts/can_cp_v]
    forecaster: ../artifacts/can_forecaster_l1
    sampler: cp
    num_inference_steps: 1
