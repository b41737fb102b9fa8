crop_padding: 0
dataset:
  cache_dir: null
  obs_key: observation.state
  repo_id: null
  root: /root/viva-runs/data/pointmaze_large_corrupt_seed1
  shard_by_rank: false
  weights: null
device: null
eval:
  every: 625
  maze_pairs: 1000
  num_episodes: 8
icvf:
  discount: 0.99
  expectile: 0.9
  frame_stride: 6
  intent_sametraj: false
  no_intent: false
  p_currgoal: 0.0
  p_randomgoal: 1.0
  p_samegoal: 0.5
  p_trajgoal: 0.0
  reward_scale: 1.0
  reward_shift: -1.0
  tau: 0.005
  traj_goal: uniform
log_freq: 250
mixed_precision: auto
model:
  camera_shapes: null
  crop: null
  dim_per_component: 8
  discount: 0.99
  encoder:
    type: identity
  hidden_dims:
  - 512
  - 512
  - 512
  latent_dim: 512
  layer_norm: true
  normalize_obs: true
  num_heads: 1
  obs_key: null
  obs_shape: null
  resize: null
  type: quasimetric
num_workers: 0
optimizer:
  batch_size: 1024
  eps: 1.0e-08
  grad_clip_norm: null
  lr: 0.0003
output_dir: /root/viva-runs/ladder/quasimetric
overwrite: false
qrl:
  eps: 0.05
  init_log_lambda: 0.0
reset_heads: false
resume: true
save_freq: 625
seed: 0
steps: 5625
torch_threads: null
tracker: tensorboard
value:
  path: null
wandb:
  enable: false
  entity: null
  mode: null
  project: icvf
