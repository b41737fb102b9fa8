# Prior data of the CPU RL recipe (rl_pointmaze_corrupt.yaml): PointMaze-Large with the goal
# region (one cell around the top-right cell) removed.
#   viva-convert --config_path=recipes/data_pointmaze_large_corrupt.yaml
source:
  type: pointmaze
  maze: large
  episodes: 700
  episode_length: 150
  action_noise: 0.3
  seed: 0
  corrupt: true
  corrupt_radius: 1.0
repo_id: local/pointmaze_large_corrupt
root: outputs/data/pointmaze_large_corrupt
