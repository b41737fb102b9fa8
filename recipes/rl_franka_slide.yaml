# Online RL on Franka Kitchen's slide cabinet (FrankaKitchen-v1, 9 joint velocities in [-1, 1], 50-step
# episodes, reward 1 at every step the door is slid open past the task's threshold, scored by return), CPU
# size. Prior data: the expert's noisy FAILURES only (recipes/data_franka_slide.yaml: 100 failures at
# 64x64; the paper: 630 at 128x128); the value reads 64x64 images (recipes/icvf_franka_cpu.yaml,
# video pre-trained and fine-tuned on the failures; benchmarks/kitchen_value.py trains it).
# Departures for the CPU, from the ViVa paper's table and written here so they are not missed:
# - the POLICY reads the env's 59-dim state, not pixels (the table's pixel agent, --env.policy_obs=image, learns at
#   1.9 updates/s at 48 px here: benchmarks/rl_updates.py --pixels 48); the VALUE still reads images;
# - 6,000 env steps, training from step 1,000 (the table: 5,000); the sweep runs 50,000, the budget its pilot
#   ladder chose (recipes/sweep_franka_slide.yaml).
# Evaluation: the table's two points, halfway (3,000) and final (6,000), with the method's 10 episodes; curve
# points every 1,000 steps from 1,500 on (2,000, 4,000, 5,000) with 3 episodes: 29 episodes a run (was 60:
# 5 every 500 steps from the untrained policy on, benchmarks/rl_run_cost.py).
# Everything else is the table's: Q ensemble 2, UTD 1, (256, 256), batch 256, init temperature 0.1,
# backup entropy on, offline ratio 0.5, discount 0.99, tau 0.005, lr 3e-4.
# The goal image: the success frame of a noiseless expert rollout from a reset seed used by no dataset
# (benchmarks/kitchen_value.py writes it as goal_slide.npy).
#   viva-sweep --config_path=recipes/sweep_franka_slide.yaml
method: viva
env:
  type: franka_kitchen
  task: slide
  episode_length: 50
  image_size: 64
  policy_obs: state
dataset:
  root: outputs/data/franka_slide
value:
  path: outputs/kitchen_value/runs/slide_video_pretrained_finetuned/final
goal:
  file: outputs/kitchen_value/goal_slide.npy
beta: 0.1  # the pilot (seed 100, not reported; results/pilots/README.md): viva opens the door from 6,000 steps, rlpd from 44,000
reward_form: value
reward_shift: 0.0
agent:
  num_critics: 2
  critic_subset: 2
  hidden_dims: [256, 256]
  utd_ratio: 1
  batch_size: 256
  init_temperature: 0.1
  backup_entropy: true
  gamma: 0.99
steps: 6000
start_training: 1000
eval_freq: 1000
eval_episodes: 10  # halfway and final
curve_episodes: 3  # the other curve points
eval_from: 1500
save_freq: 2000
