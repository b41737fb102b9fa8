# Issue 26's pilot ladder on Franka Kitchen's hinge cabinet (recipes/rl_franka_hinge.yaml; the harder cabinet in the
# paper, RLPD 21 halfway there), after slide's (recipes/pilot_franka_slide.yaml, where viva opened the door from
# 6,000 steps; recipes/pilot_cog_pickplace.yaml says how a ladder is read):
# viva and rlpd on the pilot seed 100, read at 6,000, 20,000 and 50,000 env steps off one 50,000-step run each,
# 10 evaluation episodes every 2,000 steps. beta is the recipe's (COG's ladder could not rank 0.1 and 1).
# The data, value and goal paths are the recipe's (outputs/...); runs elsewhere give them in --overrides.
#   viva-sweep --config_path=recipes/pilot_franka_hinge.yaml     # -> results/pilots/franka_hinge/{table,ladder}.md
recipe: recipes/rl_franka_hinge.yaml
methods: [viva, rlpd]
seeds: [100]
overrides: [--steps=50000, --eval_freq=2000, --eval_from=2000, --curve_episodes=10, --save_freq=2000]
ladder: [6000, 20000, 50000]
results_dir: results/pilots
runs_dir: outputs/pilots
parallel: 1
threads_per_run: 1
