# Online RL on PointMaze-Large with corrupted prior data (the goal region removed), CPU-sized.
# The paper's task: start in D4RL's reset cell (1, 1), goal in its goal cell (7, 9) (mazes.py),
# 600-step episodes ending at success; sparse reward.
# Episode length: the point mass moves at most 0.052 per step (velocity capped near 5.2, dt 0.01)
# and the shortest path is 14 cells, so even a perfect policy needs ~270 steps: 300-step episodes
# (the first sizing) leave no room to learn. 600 is about twice the optimum; a uniform random
# policy still never reaches the goal (0 of 40 episodes at 300 and at 600 steps:
# python benchmarks/random_policy.py).
# Needs the data of recipes/data_pointmaze_large_corrupt.yaml and a value trained on it with
# recipes/icvf_pointmaze_corrupt.yaml (docs/training.md: "The maze benchmark").
#   viva-rl --config_path=recipes/rl_pointmaze_corrupt.yaml --method=viva --seed=0 --output_dir=DIR
method: viva
env:
  robot: point
  maze: large
  episode_length: 600
dataset:
  root: outputs/data/pointmaze_large_corrupt
value:
  path: outputs/icvf/pointmaze_large_corrupt/final
# The potential form, beta * (gamma * V(s', g) - V(s, g)), with beta 3. Tuned on seed 0, 8000 steps
# (final success): value form beta 0.02: 0, beta 0.1: 0 (both end in the dead-end pocket beside the
# goal, where the value leaks through the wall, docs/results.md); potential beta 1: 0.2, beta 3: see docs/results.md.
# The value form pays for being near the goal at every step, so the agent settles where V is
# highest within reach, pocket included; the potential form pays only for progress.
beta: 3.0
reward_form: potential
# potential_gamma 1: beta * (V(s', g) - V(s, g)), the potential variant of the method's own code. The default
# (the agent's gamma, Ng et al.'s invariant form) also pays beta * (1 - gamma) * |V(s)| a step for standing still
# (0.6 at V -20): its batch bonus mean is +0.7, its critic's Q positive (+22 at the start) in a task that costs
# -1 a step, and seed 1 of the earlier runs ended at V -20 with Q there above Q at the start. Chosen on the
# tuning seeds 0 and 100 (results/pointmaze_corrupt/tuning_seeds/), final success:
#   invariant form 0.9 (seed 0), 0.0 (seed 100: at the false peak (7, 6) from 4k to 8k);
#   potential_gamma 1: 0.9 (seed 0), 1.0 (seed 100); bonus mean 0.01-0.09, Q at the start -20 to -18.
potential_gamma: 1.0
reward_shift: -1.0
# Departures from the method's AntMaze table (UTD 20, target subset 1, no entropy backup,
# (256, 256, 256), training from step 5,000), chosen for CPU time: UTD 2, subset 2, backup on, (256, 256),
# training from step 1,000. NOT yet shown that they leave the methods' ranking unchanged (a run of
# each setting per method is the check; --agent.utd_ratio=20 --agent.critic_subset=1
# --agent.backup_entropy=false --agent.hidden_dims='[256,256,256]' --start_training=5000 gives the table).
agent:
  num_critics: 10
  critic_subset: 2
  hidden_dims: [256, 256]
  gamma: 0.99
  utd_ratio: 2
  batch_size: 256
  backup_entropy: true
  precision: auto  # bf16 hidden layers only where the CPU/GPU has bf16 (1.2-1.5x on an AMX Xeon), float32 elsewhere
steps: 8000
start_training: 1000
# Evaluation: the table's points, halfway (4,000) and final (8,000), with 10 episodes; a curve point every 500
# steps from 1,000 on with 3 episodes (62 episodes a run; was 160: 10 every 500 steps from step 500 on).
eval_freq: 500
eval_episodes: 10  # halfway and final
curve_episodes: 3  # the other curve points
eval_from: 1000
save_freq: 2000
