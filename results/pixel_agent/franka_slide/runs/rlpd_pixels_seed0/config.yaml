agent:
  action_clip: 0.99999
  backup_entropy: true
  batch_size: 256
  critic_subset: 2
  gamma: 0.99
  hidden_dims:
  - 256
  - 256
  init: orthogonal
  init_temperature: 0.1
  lr: 0.0003
  num_critics: 2
  pixels:
    channels:
    - 32
    - 64
    - 128
    - 256
    kernel_size: 3
    latent_dim: 50
    shift_pad: 4
    stride: 2
  precision: auto
  seed: 0
  target_entropy: null
  tau: 0.005
  utd_ratio: 1
beta: 0.1
curve_episodes: 10
dataset:
  repo_id: null
  root: outputs/data/franka_slide
device: cpu
dreamer:
  keep_buffer: false
  overrides: []
  precision: auto
  size: paper
env:
  episode_length: 50
  image_size: 64
  policy_obs: image
  state_keys: null
  task: slide
  type: franka_kitchen
eval_episodes: 10
eval_freq: 2000
eval_from: 2000
final_eval_starts: 0
goal:
  dataset:
    repo_id: null
    root: null
  episode: 0
  file: outputs/kitchen_value/goal_slide.npy
  frame: -1
  state: null
jsrl:
  bc_hidden:
  - 256
  - 256
  bc_lr: 0.001
  bc_steps: 3000
  horizon: null
  horizon_episodes: 5
  random: false
  stages: 10
  tolerance: 0.9
  window: 5
keep_replay: false
legacy_costs: false
method: rlpd
output_dir: /root/viva-runs/sweeps/franka_slide/rlpd_pixels_seed0
potential_gamma: null
progress: false
record_dataset: false
replay_capacity: 1000000
resume: true
reward_form: value
reward_scale: 1.0
reward_shift: 0.0
save_freq: 2000
seed: 0
start_training: 1000
steps: 8000
terminal_potential: true
torch_threads: 1
value:
  path: outputs/kitchen_value/runs/slide_video_pretrained_finetuned/final
value_of: state
