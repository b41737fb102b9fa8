# The Franka Kitchen slide sweep of the paper's table at CPU size (recipes/rl_franka_slide.yaml): ViVa with the
# video pre-trained value, ViVa with the value trained on the failures alone (no video pre-training), RLPD, SAC,
# JSRL, V-PTR (the frozen ICVF image encoder's features beside the state, no value bonus) and DreamerV2 (sheeprl's,
# no prior data, reading the 64x64 images, the `tiny` world model as on COG: `small` is about 14 h a run at
# 50,000 env steps here, the paper's size about a minute per gradient step; docs/results.md 'DreamerV2 on a CPU'),
# 3 seeds each (the paper: 6). The budget comes from the pilot ladder on seed 100 (recipes/pilot_franka_slide.yaml,
# results/pilots/), given as --overrides='[--steps=...]' with the ladder's evaluation settings.
#   viva-sweep --config_path=recipes/sweep_franka_slide.yaml      # -> results/franka_slide/
recipe: recipes/rl_franka_slide.yaml
methods: [viva, viva_novideo, rlpd, sac, jsrl, vptr, dreamerv2]
seeds: [0, 1, 2]
parallel: 2
threads_per_run: 1
variants:
  viva_novideo: [--method=viva, --value.path=outputs/kitchen_value/runs/slide_scratch/final]
  dreamerv2: [--method=dreamerv2, --env.policy_obs=image, --dreamer.size=tiny]
