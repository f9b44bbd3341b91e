# Issue G, the gate on Can, confirmed on test seeds: fixed T_a 4 with inpaint4, the option chosen on
# can_coherence_pilot's calibration-block seeds (fixed 4: 1.00 undisturbed and 0.60 jumping with inpaint4 or
# select, against 0.90 / 0.60 without; inpaint4 samples once per chunk, select four times), on can_rules' 100
# test seeds, paired with can_rules' fixed 16 (no option) by benchmarks/policy_pairs.py:
#   .venv/bin/sahorizon benchmark --config benchmarks/can_coherence.yaml
#   .venv/bin/python benchmarks/policy_pairs.py results/can_rules results/can_coherence --task can --horizon 16 4 \
#       --disturbance jumping
name: can_coherence
out: ../results/can_coherence
target_avg_horizon: 4       # with rules [fixed]: T_a 4
episodes: 100
seed_start: 100000
rules: [fixed]
workers: 1
threads: 1
coherence:
  inpaint4: {mode: inpaint, steps: 4}
disturbances:
  none: {kind: none}
  jumping: {kind: jumping, trigger_distance: 0.06, magnitude: 0.02}
tasks:
  can:
    checkpoints: [../artifacts/can_policy]
