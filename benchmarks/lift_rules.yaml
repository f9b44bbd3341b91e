# Issue G: every horizon rule at T_avg 16 on Lift, DDIM-16, paired on the same test seeds, undisturbed and
# under both disturbances (fixed T_a 16 loses 22-37 points to them on this policy: lift_reaction,
# lift_coherence_pilot). Shipped models only, so the run resumes from the committed rows on any machine:
#   policy artifacts/lift_policy; forecasters artifacts/lift_forecaster (labels from the dataset's actions)
#   artifacts/lift_forecaster_policy (labels averaged over 8 policy samples, a ~ pi(.|o)) and
#   artifacts/lift_forecaster_authors (the authors' regime); README says how each was made.
#   .venv/bin/sahorizon benchmark --config benchmarks/lift_rules.yaml
name: lift_rules
out: ../results/lift_rules
target_avg_horizon: 16
episodes: 100
seed_start: 100000
# 20 calibration episodes pinned the mean T_a only to about +-0.8 (bootstrap sd of the pooled mean 0.4 for sa
# undisturbed, 0.6 moving; test runs came out at 17.2 and 16.7): the bisection's threshold is confirmed on 60
# more calibration seeds, pooled (sd ~0.2), and bisected further on all 80 where it misses
# tolerance 0.25, not 0.5: SA undisturbed on Lift met 0.5 on its 80 calibration seeds (15.65) and then
# averaged 15.39 on the test seeds, off target; the mean of 80 episodes' T_a has an sd of about 0.2
calibration: {episodes: 20, confirm_episodes: 60, seed_start: 300000, tolerance: 0.25}
# sa:policy: SA with the forecaster trained on policy-expectation labels (8 DDIM-16 samples per demo step);
# the rows already run are kept (a cell's rows do not depend on which other rules the config lists). dvac is
# left out for now: its calibration on lift/none bounced
# between mean T_a 8.4 and 18.0 for thresholds equal to four digits (16 tries, not converged; row kept in
# calibration.jsonl); see the README
# sa:authors: SA in the authors' regime (README): labels read at the fixed sigma 0.03, in-sample, from a score model
# trained with the Jacobian penalty whose weight (0.01) benchmarks/jacobian_penalty.py chose on held-out demos
# (runs/lift_scores_jac0.01), and their forecaster artifacts/lift_forecaster_authors
rules: [fixed, oracle, sa, random, "sa:policy", "sa:authors"]
rule_options:
  # far 24, not T_H: chosen on calibration seeds (lift_oracle_far.yaml); with far = T_H the oracle lost 22
  # points undisturbed, because 32-step chunks cost this policy success wherever they run.
  # plan_gripper: the lookahead reads the plan's gripper command. Without it (300 moving rows, superseded)
  # every first chunk went unchecked, since the fingers start half closed, and carried the hand blind from
  # 20 cm to the cube: the moving cube triggered during that chunk in 218 of 300 episodes (oracle 0.49)
  oracle: {radius: 0.10, lookahead: true, open_only: true, far: 24, plan_gripper: true}
# fixed 2: issue G's list (fixed 2 / 4 / 8 / 16), added in session 18; its cells run 100 seeds like 4 / 8 / 32
pareto: {exec_horizons: [2, 4, 8, 32]}
# the headline pairs (each rule vs fixed 16, disturbed) to a paired half-width of 0.05: the first 100 pairs
# under the moving cube disagreed on 15-19 % of seeds, which asks for 231-291 pairs (report's last column)
headline: {episodes: 300, disturbances: [moving, jumping]}
workers: 2
threads: 1
disturbances:
  none: {kind: none}
  moving: {kind: moving, trigger_distance: 0.06, speed: 0.05}
  jumping: {kind: jumping, trigger_distance: 0.06, magnitude: 0.06}
tasks:
  lift:
    checkpoints: [../artifacts/lift_policy]
    forecaster: ../artifacts/lift_forecaster
    forecasters: {"sa:policy": ../artifacts/lift_forecaster_policy, "sa:authors": ../artifacts/lift_forecaster_authors}
