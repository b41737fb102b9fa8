# COG's blocked_drawer_2_prior.npy, generated on the RoboVerse port at 2% of its size: 5,000
# attempts (size assumed) x 0.02 = 100 trajectories. pickplace_open on
# Widow250DoubleDrawerPickPlaceOpenGraspNeutral-v0, 80 steps; RoboVerse's N(0, 0.1) action noise.
# Settings: converters/cog.py (COG_DATASETS); generation time on the 2-core CPU: docs/environments.md "RoboVerse
# and COG".
#   viva-convert --config_path=recipes/data_cog_blocked_drawer_2_prior.yaml
#   viva-convert --config_path=recipes/data_cog_blocked_drawer_2_prior.yaml --source.scale=1.0 --dataset.root=...   # the full size
source:
  type: roboverse
  dataset: blocked_drawer_2_prior
  scale: 0.02
dataset:
  repo_id: local/cog_blocked_drawer_2_prior
  root: outputs/data/cog/blocked_drawer_2_prior
