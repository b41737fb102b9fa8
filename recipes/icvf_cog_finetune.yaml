# Fine-tuning of the video-pretrained COG value (docs/results.md "COG pick-and-place"): --value.path, the value of
# icvf_cog_video_pretrain.yaml, trained on the generated COG prior (grasp attempts, about 40%
# successful) and off-task drawer data (opening the drawer; taking the object out of the open
# drawer), WITHOUT the placing task data: the value curves then look at placing trajectories it
# never saw. The architecture comes from the pre-trained value; the ICVF settings are the video
# recipe's. Data: recipes/data_cog_{pickplace_prior,closed_drawer_prior,drawer_task}.yaml.
# 10,000 steps (about 29 minutes on the 2 cores with other jobs running); at 3,000 steps the
# failed grasps still rose to the successes' level (docs/results.md "COG pick-and-place").
#   viva-train --config_path=recipes/icvf_cog_finetune.yaml
dataset:
  root: [outputs/data/cog/pickplace_prior, outputs/data/cog/closed_drawer_prior, outputs/data/cog/drawer_task]
  obs_key: observation.image
value:
  path: outputs/icvf/cog_video_pretrain/final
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
steps: 10000
log_freq: 1000
save_freq: 10000
crop_padding: 3
num_workers: 0
torch_threads: 1
tracker: none
output_dir: outputs/icvf/cog_finetune
