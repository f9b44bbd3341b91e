# Issue H (with G's coherence option): can_cp_v_rules.yaml's rules with the v student's CP-1 again, each with the option
# `inpaint4` (the one chosen for Can's DDIM-16 policy on calibration-block seeds, can_coherence_pilot.yaml),
# calibrated anew with it (its own cells), on the same test seeds, so each pairs with the same rule and
# with fixed 16 without the option in results/can_cp_v_rules. With CP-1's single jump the tie is a copy:
# the first 4 actions of the new chunk are the old plan's next 4 (coherence.until 1 of 1 jump), and the
# policy's own actions start at the 5th. Fixed 4 with the option is the coherence gate's cell. (It replaces
# can_cp_rules_inpaint.yaml, written for the edm student artifacts/can_cp_edm and never run.)
#   .venv/bin/sahorizon benchmark --config benchmarks/can_cp_v_rules_inpaint.yaml
#   .venv/bin/python benchmarks/policy_pairs.py results/can_cp_v_rules results/can_cp_v_rules_inpaint --task can \
#       --disturbance none --rule sa
# off_target_episodes: a calibrated cell whose test episodes average a T_a outside 16 +- 0.5 is
# recalibrated once on 160 more calibration seeds and run again (issue G: recalibrated, not reported).
name: can_cp_v_rules_inpaint
out: ../results/can_cp_v_rules_inpaint
target_avg_horizon: 16
episodes: 100
seed_start: 100000
calibration: {episodes: 20, confirm_episodes: 140, seed_start: 300000, tolerance: 0.25, off_target_episodes: 160}
rules: [fixed, sa, random, oracle, dvac]
rule_options:
  oracle: {radius: 0.10, lookahead: true, open_only: true, far: 32, plan_gripper: true}
  dvac: {samples: 4}
pareto: {exec_horizons: [4]}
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
    checkpoints: [../artifacts/can_cp_v]
    forecaster: ../artifacts/can_forecaster_l1
    sampler: cp
    num_inference_steps: 1
