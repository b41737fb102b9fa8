# The default dataset: D4RL-"diverse"-style PointMaze-Medium data with the goal region removed.
#   viva-convert --config_path=recipes/data_pointmaze_medium_corrupt.yaml
source:
  type: pointmaze
  maze: medium
  episodes: 400
  episode_length: 150
  action_noise: 0.3
  seed: 0
  corrupt: true          # drop every episode that comes within corrupt_radius of the goal
  corrupt_radius: 1.0    # one cell; the goal defaults to D4RL's goal cell (6, 6), the paper's eval goal
dataset:
  repo_id: local/pointmaze_medium_corrupt
  root: outputs/data/pointmaze_medium_corrupt
