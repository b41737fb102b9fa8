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
  init_temperature: 1.0
  lr: 0.0003
  num_critics: 10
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
  seed: null
  target_entropy: null
  tau: 0.005
  utd_ratio: 2
beta: 3.0
curve_episodes: 3
dataset:
  repo_id: null
  root: /root/viva-runs/data/pointmaze_large_corrupt
device: cpu
dreamer:
  keep_buffer: false
  overrides: []
  precision: auto
  size: paper
env:
  episode_length: 600
  goal_cell: null
  maze: large
  policy_obs: state
  robot: point
  start_cell: null
  state_keys: null
  type: maze
eval_episodes: 10
eval_freq: 500
eval_from: 1000
final_eval_starts: 0
goal:
  at_success: false
  dataset:
    repo_id: null
    root: null
  episode: 0
  file: null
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
method: jsrl
output_dir: /root/viva-runs/jsrl/seed0
potential_gamma: 1.0
progress: false
record_dataset: false
replay_capacity: 1000000
resume: false
reward_form: potential
reward_scale: 1.0
reward_shift: -1.0
save_freq: 2000
seed: 0
start_training: 1000
steps: 8000
terminal_potential: true
torch_threads: 1
value:
  path: outputs/icvf/pointmaze_large_corrupt/final
value_of: state
