# Franka Kitchen hinge failures, CPU size: the expert (viva_lerobot/envs/kitchen/expert.py) with
# N(0, 0.2^2) action noise on FrankaKitchen-v1's hinge cabinet (right door to 1.45 rad), every success dropped, 50-step
# failures with the 59-dim state and a 64x64 image (rendered without shadows or reflections).
# The paper's data are 1013 failures at 128x128: drop `failures` and `image_size` below (the
# converter's defaults) on a bigger machine. Time here: see docs/environments.md "Franka Kitchen".
#   viva-convert --config_path=recipes/data_franka_hinge.yaml
source:
  type: franka_kitchen
  task: hinge
  failures: 100
  noise: 0.2
  horizon: 50
  image_size: 64
  seed: 0
  shard_failures: 25
dataset:
  repo_id: local/franka_hinge_failures
  root: outputs/data/franka_hinge
