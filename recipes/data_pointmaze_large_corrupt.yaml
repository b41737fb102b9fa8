# Prior data of the CPU RL recipe (rl_pointmaze_corrupt.yaml): PointMaze-Large with the goal
# region (one cell around the top-right cell) removed.
# 600-frame episodes (the first sizing was 700 x 150): a trajectory goal can then lie across the
# maze (crossing it takes ~350-600 frames), so the value is trained on far pairs instead of
# extrapolating to them from pairs at most 150 frames apart. 320 episodes, 71 dropped by the
# corruption: 249 episodes, 149,400 frames (about 2 minutes here).
#   viva-convert --config_path=recipes/data_pointmaze_large_corrupt.yaml
source:
  type: pointmaze
  maze: large
  episodes: 320
  episode_length: 600
  action_noise: 0.3
  seed: 0
  corrupt: true
  corrupt_radius: 1.0
dataset:
  repo_id: local/pointmaze_large_corrupt
  root: outputs/data/pointmaze_large_corrupt
