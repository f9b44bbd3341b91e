# Issue G: Can's adaptive rules with the coherence option that met the gate on Can (inpaint4, chosen on
# can_coherence_pilot's calibration-block seeds; can_coherence: fixed 4 + inpaint4 0.96 / 0.75 against
# fixed 16's 0.93 / 0.68 undisturbed / jumping). Same rules, calibration protocol, forecaster, disturbances
# and 100 test seeds as can_rules.yaml; each rule is calibrated anew with the option (its own cell). Paired
# with can_rules' fixed 16 (no option) and with the same rule without the option:
#   .venv/bin/sahorizon benchmark --config benchmarks/can_rules_inpaint.yaml --disturbance jumping
#   .venv/bin/python benchmarks/policy_pairs.py results/can_rules results/can_rules_inpaint --task can \
#       --disturbance jumping --rule sa
name: can_rules_inpaint
out: ../results/can_rules_inpaint
target_avg_horizon: 16
episodes: 100
seed_start: 100000
calibration: {episodes: 20, confirm_episodes: 140, seed_start: 300000, tolerance: 0.25}
rules: [sa, random, oracle]
rule_options:
  oracle: {radius: 0.10, lookahead: true, open_only: true, far: 32, plan_gripper: true}
coherence:
  inpaint4: {mode: inpaint, steps: 4}
workers: 1
threads: 1
disturbances:
  none: {kind: none}
  moving: {kind: moving, trigger_distance: 0.06, speed: 0.10}
  jumping: {kind: jumping, trigger_distance: 0.06, magnitude: 0.02}
tasks:
  can:
    checkpoints: [../artifacts/can_policy]
    forecaster: ../artifacts/can_forecaster
