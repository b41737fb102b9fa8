# Video pre-training of the COG value (the value-curve figure of docs/results.md "COG pick-and-place"): the
# small image ICVF of icvf_video_cpu.yaml at RoboVerse's 48x48 frames, on the shared real videos
# (../shared/data/videos: two generic clips and four robot demos) converted at 48 px and 10 fps.
# D4PG encoder 16-32-64-64 with batch 32 and one torch thread (what benchmarks/video_value.py
# found to learn in minutes on 2 cores), random crop with 3 px edge padding (4 px at 64 px, scaled).
#   viva-convert --source.type=video_folder --source.root=../shared/data/videos --source.fps=10 \
#       --source.size=48 --dataset.repo_id=local/videos48 --dataset.root=outputs/data/videos48
#   viva-train --config_path=recipes/icvf_cog_video_pretrain.yaml
dataset:
  root: outputs/data/videos48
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
steps: 2000
log_freq: 200
save_freq: 2000
crop_padding: 3
num_workers: 0
torch_threads: 1
tracker: none
output_dir: outputs/icvf/cog_video_pretrain
