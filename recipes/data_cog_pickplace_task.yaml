# COG's pickplace_task.npy, generated on the RoboVerse port at 5% of its size: 5,000 placing
# attempts (COG: about 90% successful) x 0.05 = 250 trajectories. place on Widow250PlaceTray-v0 (the
# shed starts in the gripper), 40 steps, failures kept; RoboVerse's N(0, 0.1) action noise.
# Settings: converters/cog.py (COG_DATASETS); generation time on the 2-core CPU: docs/environments.md "RoboVerse
# and COG".
#   viva-convert --config_path=recipes/data_cog_pickplace_task.yaml
#   viva-convert --config_path=recipes/data_cog_pickplace_task.yaml --source.scale=1.0 --dataset.root=...   # the full size
source:
  type: roboverse
  dataset: pickplace_task
  scale: 0.05
dataset:
  repo_id: local/cog_pickplace_task
  root: outputs/data/cog/pickplace_task
