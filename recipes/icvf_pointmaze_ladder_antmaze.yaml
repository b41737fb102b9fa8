# Issue 40's value-budget ladder, setting 1: the method's AntMaze settings on the maze recipe
# (recipes/icvf_pointmaze_corrupt.yaml): discount 0.999, Polyak 0.005, frame stride 1 (the recipe: 0.99, 0.02, 6),
# 300,000 steps at batch 256 (76.8M samples; the recipe: 15,000), a checkpoint every 25,000 steps, each measured by
# benchmarks/value_ladder.py. On the tuning data (data seed 1) only:
#   viva-train --config_path=recipes/icvf_pointmaze_ladder_antmaze.yaml --dataset.root=DATA_SEED1 --output_dir=DIR
dataset:
  obs_key: observation.state
model:
  type: monolithic
  encoder:
    type: identity
  hidden_dims: [512, 512, 512]
  num_heads: 2
  layer_norm: true
icvf:
  discount: 0.999
  expectile: 0.9
  tau: 0.005
  p_trajgoal: 0.9
  p_randomgoal: 0.0
  p_currgoal: 0.1
  frame_stride: 1
  p_samegoal: 0.5
  intent_sametraj: true
  reward_scale: 1.0
  reward_shift: -1.0
optimizer:
  lr: 3.0e-4
  eps: 1.0e-8
  batch_size: 256
steps: 300000
log_freq: 1000
save_freq: 25000
eval:
  every: 25000
  num_episodes: 8
mixed_precision: auto
num_workers: 0
