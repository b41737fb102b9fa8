# Issue 40's value-budget ladder, setting 2: OGBench's GCIVL settings on the maze recipe. GCIVL is the ICVF with
# the outcome always the intent (p_samegoal 1: V(s, g) with the expectile weight from g's own advantage), goals
# 0.2 current / 0.5 trajectory / 0.3 random with intents drawn from the same mixture (intent_sametraj false),
# trajectory offsets geometric with p = 1 - discount (value_geom_sample), Polyak 0.005, batch 1024; discount 0.99
# and the recipe's frame stride 6 (one value step 60 ms of the 100 Hz data, so the discount's horizon spans the
# maze as in the recipe). 75,000 steps x 1024 = 76.8M samples, the same as setting 1; a checkpoint every 6,250.
#   viva-train --config_path=recipes/icvf_pointmaze_ladder_gcivl.yaml --dataset.root=DATA_SEED1 --output_dir=DIR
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
  discount: 0.99
  expectile: 0.9
  tau: 0.005
  p_trajgoal: 0.5
  p_randomgoal: 0.3
  p_currgoal: 0.2
  frame_stride: 6
  traj_goal: geometric
  p_samegoal: 1.0
  intent_sametraj: false
  reward_scale: 1.0
  reward_shift: -1.0
optimizer:
  lr: 3.0e-4
  eps: 1.0e-8
  batch_size: 1024
steps: 75000
log_freq: 250
save_freq: 6250
eval:
  every: 6250
  num_episodes: 8
mixed_precision: auto
num_workers: 0
