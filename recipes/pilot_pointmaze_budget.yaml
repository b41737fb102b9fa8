# Issue 25 item 3: is 8,000 env steps too short for the maze claim? In the 8,000-step sweep
# (results/pointmaze_corrupt/) every viva seed finds the goal, then falls into the false peak (7, 6); the two
# seeds that came back had met the sparse reward 4-5 times in training. This ladder asks, on the pilot seed 100
# (never reported), whether a longer run keeps coming back: one 24,000-step viva run read at 8,000, 16,000 and
# 24,000 steps (10 evaluation episodes every 500 steps, as the sweep's halfway and final ones).
#   viva-sweep --config_path=recipes/pilot_pointmaze_budget.yaml   # -> results/pilots/pointmaze_corrupt/{table,ladder}.md
# Result (results/pilots/README.md): 1.00 / 0.00 / 0.80 at the three rungs, oscillating all along; the sweep keeps 8,000.
# Its data and value paths are the recipe's (outputs/...); runs elsewhere give them in --overrides.
recipe: recipes/rl_pointmaze_corrupt.yaml
methods: [viva]
seeds: [100]
overrides: [--steps=24000, --curve_episodes=10, --final_eval_starts=5]
ladder: [8000, 16000, 24000]
results_dir: results/pilots
runs_dir: outputs/pilots
parallel: 1
threads_per_run: 1
