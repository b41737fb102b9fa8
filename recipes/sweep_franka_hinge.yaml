# The Franka Kitchen hinge sweep of the paper's table at CPU size (recipes/rl_franka_hinge.yaml): ViVa with the
# video pre-trained value, ViVa with the value trained on the failures alone (no video pre-training),
# RLPD, SAC, JSRL and DreamerV2 (sheeprl's, no prior data, reading the 64x64 images, with the `small` world
# model: the paper's size runs about a minute per gradient step here; docs/results.md 'DreamerV2 on a CPU'), 3 seeds each (the paper: 6).
# NOT RUN here (see docs/results.md 'Franka Kitchen'): at this size the pilot learned nothing, and the sweep is 15 runs
# of about 12 minutes each on one core, plus 3 DreamerV2 runs of about 1.7 hours each
# (benchmarks/dreamer_steps.py --size small).
#   viva-sweep --config_path=recipes/sweep_franka_hinge.yaml      # -> results/franka_hinge/
recipe: recipes/rl_franka_hinge.yaml
methods: [viva, viva_novideo, rlpd, sac, jsrl, dreamerv2]
seeds: [0, 1, 2]
parallel: 2
threads_per_run: 1
variants:
  viva_novideo: [--method=viva, --value.path=outputs/kitchen_value/runs/hinge_scratch/final]
  dreamerv2: [--method=dreamerv2, --env.policy_obs=image, --dreamer.size=small]
