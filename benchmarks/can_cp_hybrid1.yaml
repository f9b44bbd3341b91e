# Issue H: Can's --output hybrid consistency student (artifacts/can_cp_hybrid: EDM's read at the top level
# only, --chain-steps 1; README "Consistency Policy" says how it was made and how it was chosen on selection
# seeds), CP-1, at fixed T_a 16 undisturbed on the same 100 test seeds as its DDIM-16 teacher's row in
# results/can_rules:
#   .venv/bin/sahorizon benchmark --config benchmarks/can_cp_hybrid1.yaml
#   .venv/bin/python benchmarks/policy_pairs.py results/can_rules results/can_cp_hybrid1 \
#       results/can_cp_hybrid3 --task can
name: can_cp_hybrid1
out: ../results/can_cp_hybrid1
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
    checkpoints: [../artifacts/can_cp_hybrid]
    sampler: cp
    num_inference_steps: 1
