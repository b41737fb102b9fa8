# The Franka Kitchen slide sweep of the paper's table at CPU size (recipes/rl_franka_slide.yaml): ViVa with the
# video pre-trained value, ViVa with the value trained on the failures alone (no video pre-training), RLPD, SAC,
# JSRL, V-PTR (the frozen ICVF image encoder's features beside the state, no value bonus) and DreamerV2 (sheeprl's,
# no prior data, reading the 64x64 images, the `tiny` world model as on COG: `small` is about 14 h a run at
# 50,000 env steps here, the paper's size about a minute per gradient step; docs/results.md 'DreamerV2 on a CPU'),
# 3 seeds each (the paper: 6). The budget, 50,000 env steps, comes from the pilot ladder on seed 100
# (recipes/pilot_franka_slide.yaml, results/pilots/README.md): the smallest rung where both viva (from 6,000 steps)
# and rlpd (from 44,000) open the door. Evaluations as the ladder's: 10 episodes every 2,000 steps. About 12.4
# core-hours (3 x (3 x 39 + 3 x 21 + 68) min on an AMD EPYC core).
#   viva-sweep --config_path=recipes/sweep_franka_slide.yaml      # -> results/franka_slide/
recipe: recipes/rl_franka_slide.yaml
methods: [viva, viva_novideo, rlpd, sac, jsrl, vptr, dreamerv2]
seeds: [0, 1, 2]
parallel: 2
threads_per_run: 1
overrides: [--steps=50000, --eval_freq=2000, --eval_from=2000, --curve_episodes=10, --save_freq=2000]
variants:
  viva_novideo: [--method=viva, --value.path=outputs/kitchen_value/runs/slide_scratch/final]
  dreamerv2: [--method=dreamerv2, --env.policy_obs=image, --dreamer.size=tiny]
