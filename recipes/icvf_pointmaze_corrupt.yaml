# ICVF on the generated PointMaze-Medium data with the goal region removed (state x, y, vx, vy),
# sized for about 10 minutes on a 2-core CPU.
# The method's antmaze settings: monolithic V = MLP(concat[s, s+, z]), 2 heads of [512, 512, 512]
# with LayerNorm, expectile 0.9, Polyak 0.005, goal mix 0.8/0.1/0.1, p_samegoal 0.5,
# intent_sametraj, Adam lr 3e-4 eps 1e-8, batch 256.
# Departure for the CPU budget: discount 0.99 (the method's antmaze uses 0.999; with 0.999 the
# value needs ~10x more steps to propagate over the maze than a 10-minute CPU run gives).
#   viva-train --config_path=recipes/icvf_pointmaze_corrupt.yaml --dataset.root=R --output_dir=DIR
dataset:
  obs_key: observation.state
model:
  type: monolithic
  encoder:
    type: identity
  hidden_dims: [512, 512, 512]
  num_heads: 2
  layer_norm: true
icvf:
  discount: 0.99
  expectile: 0.9
  tau: 0.005
  p_trajgoal: 0.8
  p_randomgoal: 0.1
  p_currgoal: 0.1
  p_samegoal: 0.5
  intent_sametraj: true
  reward_scale: 1.0
  reward_shift: -1.0
optimizer:
  lr: 3.0e-4
  eps: 1.0e-8
  batch_size: 256
steps: 15000
log_every: 250
save_every: 2500
eval:
  every: 2500
  num_episodes: 8
num_workers: 1
