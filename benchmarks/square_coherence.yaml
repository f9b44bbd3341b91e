# Issue K: does the coherence option inpaint4 (chosen for Can's DDIM-16 policy on calibration-block seeds,
# can_coherence_pilot.yaml; not chosen again here) remove the loss of Square's shipped policy at short
# chunks? Fixed T_a 8 with the option, undisturbed, on the 50 test seeds of the shipped policy's eval rows,
# paired with them (fixed 8 and 32 without the option) by benchmarks/delta_comparison.py:
#   .venv/bin/sahorizon benchmark --config benchmarks/square_coherence.yaml
#   .venv/bin/python benchmarks/delta_comparison.py --first results/square_recipe/test_square_policy_ta8.jsonl \
#       --second results/square_coherence/results.jsonl --out /tmp/sq8_inpaint
name: square_coherence
out: ../results/square_coherence
target_avg_horizon: 8       # with rules [fixed]: T_a 8
episodes: 50
seed_start: 100000
rules: [fixed]
workers: 1
threads: 1
coherence:
  inpaint4: {mode: inpaint, steps: 4}
disturbances:
  none: {kind: none}
tasks:
  square:
    checkpoints: [../artifacts/square_policy]
