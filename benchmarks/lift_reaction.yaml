# Does reacting sooner help this policy? Fixed T_a 32 (the longest blind stretch, so the delay spans 1..32)
# on Lift with the shipped policy (no training needed to rerun), 100 test episodes per cell: undisturbed
# (is T_a 32 by itself the problem?) and under the moving and the jumping object, where the reaction delay
# (steps executed blind after the disturbance first shows) falls where the episode's course puts it,
# not where a rule chooses.
#   .venv/bin/sahorizon benchmark --config benchmarks/lift_reaction.yaml
#   .venv/bin/python benchmarks/reaction_delay.py results/lift_reaction --rule fixed --horizon 32 --bins 1,9,17,33
name: lift_reaction
out: ../results/lift_reaction
target_avg_horizon: 32      # with rules [fixed]: T_a 32
episodes: 100
seed_start: 100000
rules: [fixed]
pareto: {exec_horizons: [16]}   # and fixed T_a 16, the horizon of the other tables, on the same seeds
workers: 1
threads: 1
disturbances:
  none: {kind: none}
  moving: {kind: moving, trigger_distance: 0.06, speed: 0.05}
  jumping: {kind: jumping, trigger_distance: 0.06, magnitude: 0.06}
tasks:
  lift:
    checkpoints: [../artifacts/lift_policy]
