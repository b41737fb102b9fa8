# Online RL on COG pick-and-place (viva/Widow250PickTray-v0, the toolkit's RoboVerse port: 8-dim actions,
# 40-step episodes, reward 1 at every step the object is in the tray, scored by return, no end at success).
# Prior data: the generated grasp attempts (recipes/data_cog_pickplace_prior.yaml: 500 attempts, about 50%
# grasps), WITHOUT reward (the paper: no prior dataset has the task's reward; RLPD sees 0 there).
# The value: video pre-trained, fine-tuned on the grasps and the drawer data, never on placing
# (recipes/icvf_cog_finetune.yaml). The goal image: the last frame of placing episode 0 of
# recipes/data_cog_pickplace_task.yaml (the object in the tray), a dataset neither the value nor the
# agent trains on.
# Departures for the CPU, from the ViVa paper's table, written here so they are not missed:
# - the POLICY reads the env's state (arm state and object position), not pixels (the pixel agent,
#   --env.policy_obs=image, learns at 1.9 updates/s at 48 px here: benchmarks/rl_updates.py --pixels 48);
#   the VALUE reads the 48x48 images; the pixel agent reads one frame (RLPD's own pixel code stacks 3:
#   rlpd/wrappers/pixels.py num_stack=3; the method's table lists no stack; viva_lerobot/rl/pixels.py);
# - 6,000 env steps, training from step 1,000 (the table: 5,000).
# Evaluation: the table's two points, halfway (3,000) and final (6,000), with the method's 10 episodes; curve
# points every 1,000 steps from 1,500 on (2,000, 4,000, 5,000) with 3 episodes: 29 episodes a run (was 60:
# 5 every 500 steps from the untrained policy on, benchmarks/rl_run_cost.py).
# Everything else is the table's: Q ensemble 2, UTD 1, (256, 256), batch 256, init temperature 0.1,
# backup entropy on, offline ratio 0.5, discount 0.99.
#   viva-rl --config_path=recipes/rl_cog_pickplace.yaml --method=viva --seed=0 --output_dir=DIR
method: viva
env:
  type: roboverse
  policy_obs: state
dataset:
  root: outputs/data/cog/pickplace_prior
value:
  path: outputs/icvf/cog_finetune/final
goal:
  dataset:
    root: outputs/data/cog/pickplace_task
  episode: 0
  frame: -1
# beta: the paper's table does not give it for COG. On the pilot seed 100 (results/pilots/README.md) V spans about
# [-4, 0] on the task's frames, so the bonus is -0.16 to -0.22 a step at 0.1 and -1.6 to -2.1 at 1, against the
# task's 1 a step in the tray; both scored 0 to 50,000 steps, so the pilot cannot choose, and 0.1 stays.
beta: 0.1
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
