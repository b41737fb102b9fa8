# The COG pick-and-place sweep of the paper's table at CPU size (recipes/rl_cog_pickplace.yaml): ViVa, its two
# ablations of the paper (without video pre-training, without the off-task drawer data), RLPD, SAC, JSRL, V-PTR
# and DreamerV2 (sheeprl's, reading the 48x48 images, the `tiny` world model: the paper's size takes about a
# minute per gradient step here, docs/results.md 'DreamerV2 on a CPU'), 3 seeds each (the paper: 8).
# The budget comes from the pilot ladder on seed 100 (recipes/pilot_cog_pickplace.yaml, results/pilots/).
# The ablations' values (the recipe's steps and ICVF settings, one thing changed each):
#   viva-train --config_path=recipes/icvf_cog_video_pretrain.yaml --steps=10000 --save_freq=2000 \
#       --dataset.root='[outputs/data/cog/pickplace_prior,outputs/data/cog/closed_drawer_prior,outputs/data/cog/drawer_task]' \
#       --output_dir=outputs/icvf/cog_novideo          # the fine-tuning's data and steps from scratch: no video
#   viva-train --config_path=recipes/icvf_cog_finetune.yaml --dataset.root='[outputs/data/cog/pickplace_prior]' \
#       --output_dir=outputs/icvf/cog_finetune_nooff   # video pre-trained, fine-tuned on the grasps alone
#   viva-sweep --config_path=recipes/sweep_cog_pickplace.yaml      # -> results/cog_pickplace/
# The pixel agent once (the paper's agents read pixels; DrQ-RLPD, one 48x48 frame: recipes/rl_cog_pickplace.yaml),
# beside the state-policy runs, one seed (about 1.9 updates/s here: benchmarks/rl_updates.py --pixels 48):
#   viva-sweep --config_path=recipes/sweep_cog_pickplace.yaml --methods='[viva_pixels,rlpd_pixels]' --seeds='[0]'
recipe: recipes/rl_cog_pickplace.yaml
methods: [viva, viva_novideo, viva_nooffdata, rlpd, sac, jsrl, vptr, dreamerv2]
seeds: [0, 1, 2]
parallel: 2
threads_per_run: 1
variants:
  viva_novideo: [--method=viva, --value.path=outputs/icvf/cog_novideo/final]
  viva_nooffdata: [--method=viva, --value.path=outputs/icvf/cog_finetune_nooff/final]
  dreamerv2: [--method=dreamerv2, --env.policy_obs=image, --dreamer.size=tiny]
  viva_pixels: [--method=viva, --env.policy_obs=image]
  rlpd_pixels: [--method=rlpd, --env.policy_obs=image]
