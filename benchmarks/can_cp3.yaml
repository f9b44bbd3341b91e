# Issue H: the Consistency Policy student of artifacts/can_policy, CP-3, at fixed T_a 16 undisturbed on the
# same 100 test seeds as its DDIM-16 teacher's row in results/can_rules (paired by benchmarks/policy_pairs.py).
# The student is shipped (artifacts/can_cp; README says how it was made), so the run resumes from the
# committed rows on any machine. artifacts/can_cp is runs/can_cp/best (step 2500; the Lift command of README
# "Consistency Policy" on artifacts/can_policy and data/can.hdf5) through benchmarks/export_half.py.
#   .venv/bin/sahorizon benchmark --config benchmarks/can_cp3.yaml
#   .venv/bin/python benchmarks/policy_pairs.py results/can_rules results/can_cp1 results/can_cp3 --task can
name: can_cp3
out: ../results/can_cp3
target_avg_horizon: 16
episodes: 100
seed_start: 100000
rules: [fixed]
workers: 1
threads: 1
disturbances:
  none: {kind: none}
tasks:
  can:
    checkpoints: [../artifacts/can_cp]
    sampler: cp
    num_inference_steps: 3
