# Issues G and H: every horizon rule at T_avg 16 on Lift, with the consistency student CP-1
# (artifacts/lift_cp_edm: train consistency --output edm, README "Consistency Policy") as the policy, paired on
# the same test seeds as lift_rules.yaml's DDIM-16 cells, undisturbed and under the same disturbances, with the
# same calibration protocol and rule settings. SA's forecaster is the 1-layer one (artifacts/lift_forecaster_l1,
# runs/lift_forecaster_l1 of results/forecaster_width: train forecaster --n-layers 1, otherwise as the shipped
# one), whose features + forecast + eq. 21 cost 7-8 % of a CP-1 sampling (the 2-layer one's 9-11 %).
# dvac reads an ensemble of 4 CP-1 chunks per sampling (rule_options.dvac.samples; CP-1's own trace holds one
# estimate, which has no variance). The fixed cells first
# (fixed 16 undisturbed is issue H's CP-1 figure), then the rest:
#   .venv/bin/sahorizon benchmark --config benchmarks/lift_cp_rules.yaml --rule fixed --disturbance none
#   .venv/bin/sahorizon benchmark --config benchmarks/lift_cp_rules.yaml
# off_target_episodes: a calibrated cell whose test episodes average a T_a outside 16 +- 0.5 is
# recalibrated once on 80 more calibration seeds and run again (issue G: recalibrated, not reported).
name: lift_cp_rules
out: ../results/lift_cp_rules
target_avg_horizon: 16
episodes: 100
seed_start: 100000
calibration: {episodes: 20, confirm_episodes: 60, seed_start: 300000, tolerance: 0.25, off_target_episodes: 80}
rules: [fixed, sa, random, oracle, dvac]
rule_options:
  oracle: {radius: 0.10, lookahead: true, open_only: true, far: 24, plan_gripper: true}
  dvac: {samples: 4}
pareto: {exec_horizons: [4, 8, 32]}
workers: 1
threads: 1
disturbances:
  none: {kind: none}
  moving: {kind: moving, trigger_distance: 0.06, speed: 0.05}
  jumping: {kind: jumping, trigger_distance: 0.06, magnitude: 0.06}
tasks:
  lift:
    checkpoints: [../artifacts/lift_cp_edm]
    forecaster: ../artifacts/lift_forecaster_l1
    sampler: cp
    num_inference_steps: 1
