# Issue 26's pilot ladder on COG pick-place (recipes/rl_cog_pickplace.yaml), on the pilot seed 100 (never a
# reported seed): viva and rlpd, read at 6,000, 20,000 and 50,000 env steps off one 50,000-step run each
# (viva-sweep's `ladder`: nothing in the agent depends on the total budget, so the evaluation at step B is
# what a run of budget B gives), every evaluation with the table's 10 episodes, every 2,000 steps.
# viva_beta0.01 is the beta candidate beside the recipe's 0.1 (the value's discount 0.98 makes V span
# about [-50, 0]: beta 0.1 gives a bonus of up to -5 a step against the task's 1, 0.01 up to -0.5).
# The data and value paths are the recipe's (outputs/...); runs elsewhere give them in --overrides.
#   viva-sweep --config_path=recipes/pilot_cog_pickplace.yaml     # -> results/pilots/cog_pickplace/{table,ladder}.md
recipe: recipes/rl_cog_pickplace.yaml
methods: [viva, rlpd, viva_beta0.01]
variants:
  viva_beta0.01: [--method=viva, --beta=0.01]
seeds: [100]
overrides: [--steps=50000, --eval_freq=2000, --eval_from=2000, --curve_episodes=10, --save_freq=2000]
ladder: [6000, 20000, 50000]
results_dir: results/pilots
runs_dir: outputs/pilots
parallel: 1
threads_per_run: 1
