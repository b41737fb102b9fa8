# Issue 40's value-budget ladder, setting 3, beyond the paper: a quasimetric value (QRL, Wang et al. 2023), as
# OGBench's QRL: IQE head, 3 x 512 LayerNorm MLP to a 512 latent in components of 8, QRL's loss with eps 0.05,
# goals all random, lr 3e-4, batch 1024. Its one step is the recipe's value step (frame stride 6: 60 ms), and V is
# given in the ICVF value's units for discount 0.99 (the recipe's): V = -(1 - 0.99^d) / (1 - 0.99).
# 75,000 steps x 1024 = 76.8M samples, as the other two settings; a checkpoint every 6,250.
#   viva-train --config_path=recipes/icvf_pointmaze_ladder_quasimetric.yaml --dataset.root=DATA_SEED1 --output_dir=DIR
dataset:
  obs_key: observation.state
model:
  type: quasimetric
  encoder:
    type: identity
  hidden_dims: [512, 512, 512]
  latent_dim: 512
  dim_per_component: 8
  layer_norm: true
icvf:
  discount: 0.99
  p_trajgoal: 0.0
  p_randomgoal: 1.0
  p_currgoal: 0.0
  frame_stride: 6
qrl:
  eps: 0.05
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
