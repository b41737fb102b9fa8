# The image ICVF of the Franka Kitchen cabinets, CPU size: the architecture of the video
# pre-training (recipes/icvf_video_cpu.yaml with the 16-32-64-64 encoder and batch 32 that
# benchmarks/video_value.py uses), so `--value.path=<video value>` fine-tunes it and the same recipe
# without --value.path trains the no-pre-training baseline. 64x64 frames (the CPU data recipes'),
# the method's video ICVF settings (discount 0.98, expectile 0.9, goal mix 0.8/0.1/0.1,
# p_samegoal 0.5, intent_sametraj), lr 3e-4, random crop with 4 px padding.
#   viva-train --config_path=recipes/icvf_franka_cpu.yaml --dataset.root=outputs/data/franka_hinge \
#       --value.path=<video value>/final --output_dir=outputs/icvf/franka_hinge
#   python benchmarks/kitchen_value.py   # pre-training, both fine-tunings, both baselines, the figures
dataset:
  obs_key: observation.image
model:
  type: monolithic
  encoder:
    type: d4pg
    channels: [16, 32, 64, 64]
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
  batch_size: 32
steps: 3000
log_freq: 100
save_freq: 1000
eval:
  every: 1000
  num_episodes: 8
crop_padding: 4
torch_threads: 1
num_workers: 0
