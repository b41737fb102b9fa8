# The Franka Kitchen slide sweep of the paper's table at CPU size (recipes/rl_franka_slide.yaml): ViVa with the
# video pre-trained value, ViVa with the value trained on the failures alone (no video pre-training), RLPD, SAC,
# JSRL, V-PTR (the frozen ICVF image encoder's features beside the state, no value bonus) and DreamerV2 (sheeprl's,
# no prior data, reading the 64x64 images, the `tiny` world model as on COG: `small` is about 14 h a run at
# 50,000 env steps here, the paper's size about a minute per gradient step; docs/results.md 'DreamerV2 on a CPU'),
# 3 seeds each (the paper: 6). The budget, 50,000 env steps, comes from the pilot ladder on seed 100
# (recipes/pilot_franka_slide.yaml, results/pilots/README.md): the smallest rung where both viva (from 6,000 steps)
# and rlpd (from 44,000) open the door. Evaluations as the ladder's: 10 episodes every 2,000 steps. About 12
# core-hours, measured: 3 x (44 + 40 + 43 + 21 + 21 + 21 + 48) min (viva, viva_novideo, vptr, rlpd, sac, jsrl,
# dreamerv2; the table's means on an AMD EPYC core, one thread, two runs at a time).
#   viva-sweep --config_path=recipes/sweep_franka_slide.yaml      # -> results/franka_slide/
# The pixel agent once (issue 26: the paper's agents read pixels; DrQ-RLPD on one 64x64 frame), viva and rlpd on
# seed 0 beside the state-policy runs. At the sweep's 50,000 steps a pixel run is about 13 h here (0.95 s an env step
# once updates start: 382 s for steps 1,200-1,600 of `viva-rl --config_path=recipes/rl_franka_slide.yaml
# --env.policy_obs=image --seed=100 --steps=1600 --eval_freq=400 --eval_episodes=1 --curve_episodes=1
# --torch_threads=1`, AMD EPYC, one thread, beside one other run), longer than a session, whose checkpoint (with
# its image replay) does not outlive the machine; so it runs to 8,000 steps, by which the state viva has opened the
# door on every seed (results/franka_slide/README.md): 115 min (viva) and 103 min (rlpd) here, both 0 at 8,000
# (results/pixel_agent/README.md). The overrides come after the variant's arguments, so the budget is given here:
#   viva-sweep --config_path=recipes/sweep_franka_slide.yaml --methods='[viva_pixels,rlpd_pixels]' --seeds='[0]' \
#       --overrides='[--steps=8000,--eval_freq=2000,--eval_from=2000,--curve_episodes=10,--save_freq=2000]' \
#       --results_dir=results/pixel_agent     # -> results/pixel_agent/franka_slide/
recipe: recipes/rl_franka_slide.yaml
methods: [viva, viva_novideo, rlpd, sac, jsrl, vptr, dreamerv2]
seeds: [0, 1, 2]
parallel: 2
threads_per_run: 1
overrides: [--steps=50000, --eval_freq=2000, --eval_from=2000, --curve_episodes=10, --save_freq=2000]
variants:
  viva_novideo: [--method=viva, --value.path=outputs/kitchen_value/runs/slide_scratch/final]
  dreamerv2: [--method=dreamerv2, --env.policy_obs=image, --dreamer.size=tiny]
  viva_pixels: [--method=viva, --env.policy_obs=image]
  rlpd_pixels: [--method=rlpd, --env.policy_obs=image]
