# Online RL on PointMaze-Large with corrupted prior data (the goal region removed), CPU-sized.
# Start bottom-left, goal top-right, 600-step episodes ending at success; sparse reward.
# Episode length: the point mass moves at most 0.052 per step (velocity capped near 5.2, dt 0.01)
# and the shortest path is 17 cells, so even a perfect policy needs ~300 steps: 300-step episodes
# (the first sizing) left no room to learn. 600 is twice the optimum; a uniform random policy
# still never reaches the goal (0 of 40 episodes at 300, 600 and 1000 steps, measured here).
# Needs the data of recipes/data_pointmaze_large_corrupt.yaml and a value trained on it with
# recipes/icvf_pointmaze_corrupt.yaml (README: "Reproducing the results").
#   viva-rl --config_path=recipes/rl_pointmaze_corrupt.yaml --method=viva --seed=0 --output_dir=DIR
method: viva
env:
  robot: point
  maze: large
  episode_length: 600
dataset_root: outputs/data/pointmaze_large_corrupt
value_dir: outputs/icvf/pointmaze_large_corrupt/final
# beta * V(start, goal) is about -0.8 with the recipe's value (V rises from -39 at the start to 0
# at the goal along the shortest path), the scale of the method's antmaze setting (0.001 x ~-600).
beta: 0.02
reward_form: value
reward_shift: -1.0
agent:
  num_critics: 10
  critic_subset: 2
  hidden_dims: [256, 256]
  gamma: 0.99
  utd_ratio: 2
  batch_size: 256
  backup_entropy: true
  bf16: true  # hidden layers in bfloat16 (~1.2-1.5x here, AMX); set false on CPUs without bf16
steps: 8000
start_training: 1000
eval_every: 500
eval_episodes: 10
checkpoint_every: 2000
