# Issue H: the Consistency Policy student of artifacts/lift_policy, CP-1, at fixed T_a 16 undisturbed on the
# same 100 test seeds as its DDIM-16 teacher's row in results/lift_rules (paired by benchmarks/policy_pairs.py).
# The student is shipped (artifacts/lift_cp; README says how it was made), so the run resumes from the
# committed rows on any machine:
#   .venv/bin/sahorizon benchmark --config benchmarks/lift_cp1.yaml
#   .venv/bin/python benchmarks/policy_pairs.py results/lift_rules results/lift_cp1 results/lift_cp3 --task lift
name: lift_cp1
out: ../results/lift_cp1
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
    checkpoints: [../artifacts/lift_cp]
    sampler: cp
    num_inference_steps: 1
