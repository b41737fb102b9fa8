# Online RL on AntMaze-Large with corrupted prior data, the ViVa paper's AntMaze settings:
# UTD 20, critics of (256, 256, 256), K = 1 in the target's min, no backup entropy, rewards
# shifted by -1, beta 0.001 on a value trained with discount 0.999 (recipes/icvf_antmaze.yaml),
# 1000-step episodes, the paper's task (D4RL's reset cell (1, 1) to its goal cell (7, 9)).
# A GPU recipe: at UTD 20 this CPU manages a few updates per second (benchmarks/rl_updates.py).
#
# Needs the user's AntMaze data converted in gymnasium-robotics' frame, i.e. the Minari dataset
# (D4RL hdf5 files are in D4RL's frame, which viva-rl refuses for online RL):
#   viva-convert --source.type=minari --source.dataset_id=D4RL/antmaze/large-diverse-v1 \
#       --source.corrupt=true --dataset.root=outputs/data/antmaze_large_corrupt --dataset.repo_id=local/antmaze_large_corrupt
#   viva-train --config_path=recipes/icvf_antmaze.yaml --dataset.root=outputs/data/antmaze_large_corrupt \
#       --output_dir=outputs/icvf/antmaze_large_corrupt
#   viva-sweep --recipe=recipes/rl_antmaze_large_corrupt.yaml --seeds='[0,1,2,3,4]'   # 5 seeds, as in the paper
# Steps: 300,000, the length of RLPD's antmaze curves (the method's own budget is not in the notes).
method: viva
env:
  robot: ant
  maze: large
  episode_length: 1000
dataset:
  root: outputs/data/antmaze_large_corrupt
value:
  path: outputs/icvf/antmaze_large_corrupt/final
beta: 0.001
reward_form: value
reward_shift: -1.0
agent:
  num_critics: 10
  critic_subset: 1
  hidden_dims: [256, 256, 256]
  gamma: 0.99
  utd_ratio: 20
  batch_size: 256
  backup_entropy: false
  precision: auto  # bf16 hidden layers on a GPU with bf16 (compute capability 8.0+), else float32
steps: 300000
start_training: 5000
eval_freq: 10000
eval_episodes: 10
save_freq: 25000
device: cuda
