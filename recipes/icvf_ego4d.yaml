# ICVF pre-training on video (Ego4D-style clips), the ViVa paper's table:
# ResNet-v2-26 encoder (GroupNorm + weight-standardised convs) shared by s, s+ and z,
# monolithic value with 2 heads of [256, 256] + LayerNorm, batch 64, Adam lr 6e-5 eps 1.5e-4,
# discount 0.98, expectile 0.9, goal mix 0.8/0.1/0.1, p_samegoal 0.5, intent_sametraj.
# Frames are 128x128 (the method: short side 256, center crop 224, resize 128); random crop
# with 16 px edge padding, independently per image (as the first author's fork).
# A GPU recipe (bf16 autocast):
#   accelerate launch -m viva_lerobot.scripts.train --config_path=recipes/icvf_ego4d.yaml \
#     --dataset.root=R --output_dir=DIR
dataset:
  obs_key: observation.image
model:
  type: monolithic
  encoder:
    type: resnetv2_26
    stage_sizes: [2, 2, 2, 2]
    width: 64
    num_groups: 32
  hidden_dims: [256, 256]
  num_heads: 2
  layer_norm: true
icvf:
  discount: 0.98
  expectile: 0.9
  tau: 0.005
  p_trajgoal: 0.8
  p_randomgoal: 0.1
  p_currgoal: 0.1
  p_samegoal: 0.5
  intent_sametraj: true
optimizer:
  lr: 6.0e-5
  eps: 1.5e-4
  batch_size: 64
steps: 500000
log_freq: 500
save_freq: 25000
eval:
  every: 25000
  num_episodes: 8
crop_padding: 16
mixed_precision: auto  # bf16 autocast on a GPU with bf16 (compute capability 8.0+), else float32
num_workers: 4
