# Franka Kitchen slide failures, CPU size: the expert (viva_lerobot/envs/kitchen/expert.py) with
# N(0, 0.6^2) action noise on FrankaKitchen-v1's slide cabinet (door to 0.37 m), every success dropped, 50-step
# failures with the 59-dim state and a 64x64 image (rendered without shadows or reflections).
# The paper's data are 630 failures at 128x128: drop `failures` and `image_size` below (the
# converter's defaults) on a bigger machine. Time here: see docs/environments.md "Franka Kitchen".
#   viva-convert --config_path=recipes/data_franka_slide.yaml
source:
  type: franka_kitchen
  task: slide
  failures: 100
  noise: 0.6
  horizon: 50
  image_size: 64
  seed: 0
  shard_failures: 25
dataset:
  repo_id: local/franka_slide_failures
  root: outputs/data/franka_slide
