# The COG pick-and-place sweep of the paper's table at CPU size (recipes/rl_cog_pickplace.yaml): ViVa, RLPD,
# SAC, JSRL and V-PTR, 3 seeds each (the paper: 8). The paper's two ablations (ViVa without video
# pre-training, without the off-task data) need their own values (recipes/icvf_cog_finetune.yaml without
# --value.path, or without the drawer datasets); add them as `variants` with --value.path once trained.
# NOT RUN here yet (docs/results.md "COG pick-and-place" says why).
#   viva-sweep --config_path=recipes/sweep_cog_pickplace.yaml      # -> results/cog_pickplace/
recipe: recipes/rl_cog_pickplace.yaml
methods: [viva, rlpd, sac, jsrl, vptr]
seeds: [0, 1, 2]
parallel: 2
threads_per_run: 1
