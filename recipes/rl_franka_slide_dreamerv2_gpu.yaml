# The DreamerV2 baseline on Franka Kitchen's slide cabinet, GPU size (sheeprl's DreamerV2, viva-rl --method=dreamerv2;
# needs the dreamer extra and sheeprl, docs/training.md 'DreamerV2'). The paper's DreamerV2: sheeprl's dreamer_v2 defaults
# (dense 400 x 4, RSSM 600, 32 x 32 latents, CNN x48, batch 16 x 50, replay ratio 0.2), images resized to DreamerV2's
# 64 x 64, no prior data; the task's 50-step episodes scored by return, 10 deterministic evaluation episodes
# (the ViVa paper's protocol).
# The env-step budget is this recipe's choice: the ViVa paper gives none for the visual tasks. NOT RUN here
# (not yet run on a GPU; on a 2-core CPU one paper-size gradient step takes about a minute: docs/results.md 'DreamerV2 on a CPU').
#   viva-sweep --recipe=recipes/rl_franka_slide_dreamerv2_gpu.yaml --methods='[dreamerv2]' --seeds='[0,1,2,3,4,5]' \
#       --parallel=2 --threads_per_run=4                       # -> results/franka_slide_dreamerv2_gpu/
method: dreamerv2
env:
  type: franka_kitchen
  task: slide
  episode_length: 50
  image_size: 64
  policy_obs: image
dreamer:
  size: paper
  precision: auto
steps: 100000
start_training: 5000  # random actions before the first update (the table's start: 5,000)
eval_freq: 5000
eval_episodes: 10
device: cuda
