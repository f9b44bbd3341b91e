# Issue G: every horizon rule at T_avg 16 on Can, DDIM-16, paired on the same test seeds, undisturbed and
# under both disturbances, as lift_rules.yaml does for Lift. Shipped models only, so the run resumes from the
# committed rows on any machine: policy artifacts/can_policy, forecasters artifacts/can_forecaster (labels from the
# dataset's actions) and artifacts/can_forecaster_policy (labels averaged over 8 policy samples, a ~ pi(.|o));
# README says how each was made.
#   .venv/bin/sahorizon benchmark --config benchmarks/can_rules.yaml
# Disturbance strengths chosen on calibration seeds (can_strength.yaml, 30 episodes each, fixed T_a 16):
# undisturbed 0.90; moving 5 cm/s 0.83, 10 cm/s 0.60, 15 cm/s 0.03; jumping 2 cm 0.60, 4 cm 0.37, 6 cm 0.37,
# 10 cm 0.13. Moving 10 cm/s and jumping 2 cm cost 30 points each, inside the issue's 20-40 band.
name: can_rules
out: ../results/can_rules
target_avg_horizon: 16
episodes: 100
seed_start: 100000
# tolerance 0.25 on 160 seeds (as lift_rules' 0.25, on twice its seeds): on 80 seeds at +-0.5, SA moving
# (16.00) and the oracle under either disturbance (16.48, 16.02) landed at 15.31, 16.74 and 17.01 on the 100
# test seeds, outside T_avg +- 0.5; the oracle's T_a varies more from episode to episode than SA's
# off_target_episodes: at 440 seeds SA moving (15.49) and the oracle moving (16.52) fell just outside 16 +- 0.5:
# recalibrated once on 160 more calibration seeds (300160-300319) and run again
calibration: {episodes: 20, confirm_episodes: 140, seed_start: 300000, tolerance: 0.25, off_target_episodes: 160}
# sa:policy: SA with the forecaster trained on policy-expectation labels (8 DDIM-16 samples of artifacts/can_policy
# per demo step, artifacts/can_forecaster_policy); the rows already run are kept (a cell's rows do not depend on
# which other rules the config lists)
# dvac added in session 18: its premise (the trace's position variance grows along the chunk) fails on Can's
# policy as on Lift's (benchmarks/dvac_profile.py --data data/can.hdf5 --policy artifacts/can_policy, rows in
# results/dvac_profile_can); its calibration is run to see whether it can be held at T_avg 16 here
rules: [fixed, oracle, sa, random, "sa:policy", dvac]
rule_options:
  # far 32 (T_H), chosen on Can's calibration seeds by Lift's rule (can_oracle_far.yaml: undisturbed fixed
  # 16/20/24/28/32 scored 0.90/0.88/0.90/0.88/0.85 on 40 seeds, none more than 5 points below 16). 32 meets
  # the rule by no margin (0.85 against 0.90); Can's policy, unlike Lift's, does not lose success to long chunks.
  oracle: {radius: 0.10, lookahead: true, open_only: true, far: 32, plan_gripper: true}
# the front: fixed 4 (the coherence check's pair), 8 and 32 around fixed 16
pareto: {exec_horizons: [4, 8, 32]}
# the headline pairs (each rule vs fixed 16, disturbed) on 440 seeds: at 300 the widest (the oracle's, discordance
# 0.26-0.28) was +-0.06 and the power helper asked for 405-417 pairs for +-0.05
headline: {episodes: 440, disturbances: [moving, jumping]}
workers: 2
threads: 1
disturbances:
  none: {kind: none}
  moving: {kind: moving, trigger_distance: 0.06, speed: 0.10}
  jumping: {kind: jumping, trigger_distance: 0.06, magnitude: 0.02}
tasks:
  can:
    checkpoints: [../artifacts/can_policy]
    forecaster: ../artifacts/can_forecaster
    forecasters: {"sa:policy": ../artifacts/can_forecaster_policy}
