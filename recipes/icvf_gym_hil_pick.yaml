# An image value for gym-hil's pick-cube as LeRobot's gym_manipulator records it (docs/lerobot.md, "From
# LeRobot's recorder to a value"): both cameras, each with an encoder of its own (viva_lerobot/cameras.py).
# The front camera (128x128) cropped to the robot and the table, rows 8-87 and columns 8-119 (the lower
# third is floor), resized to 64x88 (its aspect kept); the wrist camera resized to 64x64. The CPU video
# recipe's ICVF settings otherwise (recipes/icvf_video_cpu.yaml), its CNN at half the channels (two cameras).
#   viva-train --config_path=recipes/icvf_gym_hil_pick.yaml --dataset.root=R --output_dir=DIR
# Measured (results/gym_hil_pick/): 3,000 steps on the example's 30 training episodes in 82 min on an AMD EPYC
# (family 23, AVX2, float32, one thread); held-out report card VOC 0.996 successes / 0.607 failures, AUROC 1.00.
dataset:
  obs_key: [observation.images.front, observation.images.wrist]
model:
  type: monolithic
  encoder:
    type: d4pg
    channels: [16, 32, 64, 128]
    kernel_size: 3
    stride: 2
    latent_dim: 50
  hidden_dims: [256, 256]
  num_heads: 2
  layer_norm: true
  crop: [8, 8, 80, 112, 0, 0, 128, 128]
  resize: [64, 88, 64, 64]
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
num_workers: 0
