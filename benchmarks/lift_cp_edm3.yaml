# Issue H: the --output edm consistency student of artifacts/lift_policy (artifacts/lift_cp_edm; README
# "Consistency Policy" says how it was made), CP-3, at fixed T_a 16 undisturbed on the same 100 test seeds as
# its DDIM-16 teacher's row in results/lift_rules (CP-1's is the fixed 16 cell of lift_cp_rules.yaml):
#   .venv/bin/sahorizon benchmark --config benchmarks/lift_cp_edm3.yaml
#   .venv/bin/python benchmarks/policy_pairs.py results/lift_rules results/lift_cp_rules \
#       results/lift_cp_edm3 --task lift
name: lift_cp_edm3
out: ../results/lift_cp_edm3
target_avg_horizon: 16
episodes: 100
seed_start: 100000
rules: [fixed]
workers: 1
threads: 1
disturbances:
  none: {kind: none}
tasks:
  lift:
    checkpoints: [../artifacts/lift_cp_edm]
    sampler: cp
    num_inference_steps: 3
