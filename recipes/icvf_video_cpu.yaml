# A small video ICVF that finishes in minutes on a 2-core CPU (a smoke run of the video path):
# 64x64 frames, the small D4PG-style CNN (32-64-128-256, k3 s2, Linear(50) + LayerNorm + tanh),
# monolithic [256, 256] heads, the method's video ICVF settings otherwise (discount 0.98,
# expectile 0.9, goal mix 0.8/0.1/0.1, p_samegoal 0.5, intent_sametraj, Adam eps 1.5e-4) with a
# larger learning rate (3e-4) so that a few thousand steps already order the frames; random crop
# with 4 px edge padding (the method's 16 px at 128 px, scaled to 64 px).
#   viva-train --config_path=recipes/icvf_video_cpu.yaml --dataset.root=R --output_dir=DIR
dataset:
  obs_key: observation.image
model:
  type: monolithic
  encoder:
    type: d4pg
    channels: [32, 64, 128, 256]
    kernel_size: 3
    stride: 2
    latent_dim: 50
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
  lr: 3.0e-4
  eps: 1.5e-4
  batch_size: 64
steps: 3000
log_freq: 100
save_freq: 1000
eval:
  every: 1000
  num_episodes: 8
crop_padding: 4
# The pipeline (sample, fetch, crop) costs ~16 ms a batch against ~200 ms a step: run it in the
# training process, a worker would compete for the 2 cores.
num_workers: 0
