# The Franka Kitchen slide sweep of the paper's table at CPU size (recipes/rl_franka_slide.yaml): ViVa with the
# video pre-trained value, ViVa with the value trained on the failures alone (no video pre-training),
# RLPD, SAC and JSRL, 3 seeds each (the paper: 6).
# NOT RUN here (see README 'Franka Kitchen'): at this size the pilot learned nothing, and the sweep is 15 runs
# of about 12 minutes each on one core.
#   viva-sweep --config_path=recipes/sweep_franka_slide.yaml      # -> results/franka_slide/
recipe: recipes/rl_franka_slide.yaml
methods: [viva, viva_novideo, rlpd, sac, jsrl]
seeds: [0, 1, 2]
parallel: 2
threads_per_run: 1
variants:
  viva_novideo: [--method=viva, --value_dir=outputs/kitchen_value/runs/slide_scratch/final]
