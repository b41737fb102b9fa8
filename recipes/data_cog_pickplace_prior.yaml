# COG's pickplace_prior.npy, generated on the RoboVerse port at 5% of its size: 10,000 grasp
# attempts (COG: about 40% successful) x 0.05 = 500 trajectories. grasp_suboptimal on
# Widow250PickTray-v0, 40 steps, failures kept; RoboVerse's N(0, 0.1) action noise. Settings:
# converters/cog.py (COG_DATASETS); generation time on the 2-core CPU: docs/environments.md "RoboVerse and COG".
#   viva-convert --config_path=recipes/data_cog_pickplace_prior.yaml
#   viva-convert --config_path=recipes/data_cog_pickplace_prior.yaml --source.scale=1.0 --dataset.root=...   # the full size
source:
  type: roboverse
  dataset: pickplace_prior
  scale: 0.05
dataset:
  repo_id: local/cog_pickplace_prior
  root: outputs/data/cog/pickplace_prior
