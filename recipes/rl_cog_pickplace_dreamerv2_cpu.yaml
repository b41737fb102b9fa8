# The DreamerV2 baseline on COG pick-place (viva/Widow250PickTray-v0), CPU size: the kitchen recipes' CPU budget
# (6,000 env steps, random actions for the first 1,000, 5 evaluation episodes every 500 steps; no other method has a
# COG RL recipe yet) with the `tiny` world model (the paper's size takes about a minute per gradient step here:
# docs/results.md 'DreamerV2 on a CPU'). About 10 minutes on one core.
#   viva-sweep --recipe=recipes/rl_cog_pickplace_dreamerv2_cpu.yaml --methods='[dreamerv2]' --seeds='[0]' \
#       --results_dir=results/dreamerv2_cpu_tiny        # -> results/dreamerv2_cpu_tiny/cog_pickplace_dreamerv2_cpu/
method: dreamerv2
env:
  type: roboverse
  policy_obs: image
dreamer:
  size: tiny
steps: 6000
start_training: 1000
eval_freq: 500
eval_episodes: 5
