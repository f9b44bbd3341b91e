# Issue G, the gate on Can: fixed T_a 4 is 6 points below fixed 16 under the jumping can (can_rules, 100
# pairs, no coherence option). Does a coherence option (sahorizon.coherence) close it? Lift's pilot
# (lift_coherence_pilot.yaml) with Can's policy and Can's jump (2 cm, can_rules), on calibration-block seeds
# 310000+ (never test seeds): fixed T_a 4 with each option against fixed T_a 16, undisturbed and jumping.
#   .venv/bin/sahorizon benchmark --config benchmarks/can_coherence_pilot.yaml
name: can_coherence_pilot
out: ../results/can_coherence_pilot
target_avg_horizon: 4       # with rules [fixed]: T_a 4
episodes: 20
seed_start: 310000
rules: [fixed]
pareto: {exec_horizons: [16]}
workers: 1
threads: 1
coherence:
  none: {mode: none}
  inpaint4: {mode: inpaint, steps: 4}
  select: {mode: select, steps: 8, samples: 4}
disturbances:
  none: {kind: none}
  jumping: {kind: jumping, trigger_distance: 0.06, magnitude: 0.02}
tasks:
  can:
    checkpoints: [../artifacts/can_policy]
