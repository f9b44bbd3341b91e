# Issue H: Can's CP-1-only v student (artifacts/can_cp_v_top: train consistency --teacher artifacts/can_policy_v
# --output v --target cm --ode-steps 15 --chain-steps 1 --lr 5e-4 --warmup-steps 100 --steps 2000, stopped
# after step 1000 and exported with benchmarks/export_half.py; chosen on selection seeds 200020-200119,
# results/can_cp_selection) with 3 jump(s) at fixed T_a 16 undisturbed, on the same 100 test seeds as
# can_v.yaml (its v teacher) and can_cp_v3.yaml (the shipped 3-level v student). Paired by:
#   .venv/bin/python benchmarks/policy_pairs.py results/can_v results/can_cp_v1 results/can_cp_v_top1 results/can_cp_v_top3 --task can
name: can_cp_v_top3
out: ../results/can_cp_v_top3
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
    checkpoints: [../artifacts/can_cp_v_top]
    sampler: cp
    num_inference_steps: 3
