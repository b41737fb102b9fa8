crop_padding: 4
dataset:
  cache_dir: null
  obs_key:
  - observation.images.front
  - observation.images.wrist
  repo_id: null
  root: data/gym_hil_pick_splits/train
  shard_by_rank: false
  weights: null
device: null
eval:
  every: 1000
  maze_pairs: 1000
  num_episodes: 8
icvf:
  discount: 0.98
  expectile: 0.9
  frame_stride: 1
  intent_sametraj: true
  no_intent: false
  p_currgoal: 0.1
  p_randomgoal: 0.1
  p_samegoal: 0.5
  p_trajgoal: 0.8
  reward_scale: 1.0
  reward_shift: -1.0
  tau: 0.005
  traj_goal: uniform
log_freq: 100
mixed_precision: auto
model:
  camera_shapes: null
  crop:
  - 8
  - 8
  - 80
  - 112
  - 0
  - 0
  - 128
  - 128
  encoder:
    channels:
    - 16
    - 32
    - 64
    - 128
    kernel_size: 3
    latent_dim: 50
    stride: 2
    type: d4pg
  hidden_dims:
  - 256
  - 256
  layer_norm: true
  normalize_obs: true
  num_heads: 2
  obs_key: null
  obs_shape: null
  resize:
  - 64
  - 88
  - 64
  - 64
  type: monolithic
num_workers: 0
optimizer:
  batch_size: 64
  eps: 0.00015
  grad_clip_norm: null
  lr: 0.0003
output_dir: runs/value
overwrite: false
qrl:
  eps: 0.05
  init_log_lambda: 0.0
reset_heads: false
resume: false
save_freq: 1000
seed: 0
steps: 3000
torch_threads: null
tracker: tensorboard
value:
  path: null
wandb:
  enable: false
  entity: null
  mode: null
  project: icvf
