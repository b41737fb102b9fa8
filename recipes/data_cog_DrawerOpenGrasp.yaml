# COG's DrawerOpenGrasp.npy, generated on the RoboVerse port at 2% of its size: 5,000 attempts (size
# assumed) x 0.02 = 100 trajectories. take_out (open the drawer, then grasp) on
# Widow250DrawerOpenGrasp-v0, 50 steps; RoboVerse's N(0, 0.1) action noise. Settings:
# converters/cog.py (COG_DATASETS); generation time on the 2-core CPU: docs/environments.md "RoboVerse and COG".
#   viva-convert --config_path=recipes/data_cog_DrawerOpenGrasp.yaml
#   viva-convert --config_path=recipes/data_cog_DrawerOpenGrasp.yaml --source.scale=1.0 --dataset.root=...   # the full size
source:
  type: roboverse
  dataset: DrawerOpenGrasp
  scale: 0.02
dataset:
  repo_id: local/cog_DrawerOpenGrasp
  root: outputs/data/cog/DrawerOpenGrasp
