# Issue 26's pilot ladder on COG pick-place (recipes/rl_cog_pickplace.yaml), on the pilot seed 100 (never a
# reported seed): viva and rlpd, read at 6,000, 20,000 and 50,000 env steps off one 50,000-step run each
# (viva-sweep's `ladder`: nothing in the agent depends on the total budget, so the evaluation at step B is
# what a run of budget B gives), every evaluation with the table's 10 episodes, every 2,000 steps.
# viva_beta1 is the beta candidate beside the recipe's 0.1. The value's discount 0.98 lets V span [-50, 0], but
# where the agent goes it is near 0: the first pilot run's batch bonus was -0.20 to -0.22 at beta 0.1 (mean V
# about -2), so 0.01 (the first candidate here) would pay 0.02 a step, nothing against the task's 1; beta 1
# makes the bonus the task reward's size.
# The data and value paths are the recipe's (outputs/...); runs elsewhere give them in --overrides.
#   viva-sweep --config_path=recipes/pilot_cog_pickplace.yaml     # -> results/pilots/cog_pickplace/{table,ladder}.md
recipe: recipes/rl_cog_pickplace.yaml
methods: [viva, rlpd, viva_beta1]
variants:
  viva_beta1: [--method=viva, --beta=1.0]
seeds: [100]
overrides: [--steps=50000, --eval_freq=2000, --eval_from=2000, --curve_episodes=10, --save_freq=2000]
ladder: [6000, 20000, 50000]
results_dir: results/pilots
runs_dir: outputs/pilots
parallel: 1
threads_per_run: 1
