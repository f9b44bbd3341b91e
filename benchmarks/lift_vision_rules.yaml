# Issue J: the closed loop with images. The vision DDIM-16 policy (artifacts/lift_vision: agentview +
# robot0_eye_in_hand at 84 x 84, encoder width 16) under the moving cube, and undisturbed as the check
# that the policy itself works: fixed 16 against SA at T_avg 16 and random matched to SA's calibration.
# SA reads its forecaster from (VAE latent + proprioception): at every chunk the rule encodes the
# observation history's frames with the frame VAE (rule option vae), as the forecaster was trained
# (paper §IV-B). 50 paired test seeds per cell (every episode renders both cameras, ~0.3 s a step here).
#   .venv/bin/sahorizon benchmark --config benchmarks/lift_vision_rules.yaml
name: lift_vision_rules
out: ../results/lift_vision_rules
target_avg_horizon: 16
episodes: 50
seed_start: 100000
calibration: {episodes: 20, confirm_episodes: 40, seed_start: 300000, tolerance: 0.25}
rules: [fixed, sa, random]
rule_options:
  sa: {vae: ../artifacts/lift_vae}
workers: 1
threads: 1
disturbances:
  none: {kind: none}
  moving: {kind: moving, trigger_distance: 0.06, speed: 0.05}
tasks:
  lift:
    checkpoints: [../artifacts/lift_vision]
    forecaster: ../artifacts/lift_forecaster_latent
