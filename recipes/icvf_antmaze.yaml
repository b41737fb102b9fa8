# ICVF on AntMaze (state, 29-D), the ViVa paper's antmaze settings:
# monolithic V = MLP(concat[s, s+, z]) with 2 heads of [512, 512, 512] + LayerNorm,
# discount 0.999, expectile 0.9, Polyak 0.005, goal mix 0.8/0.1/0.1, p_samegoal 0.5,
# (the goal mix is the method's video/robot setting; the reference ICVF code's default
# is 0.5/0.3/0.2: --icvf.p_trajgoal=0.5 --icvf.p_randomgoal=0.3
# --icvf.p_currgoal=0.2 gives it; which of the two the method's AntMaze value used is not stated),
# intent never a random goal, Adam lr 3e-4 eps 1e-8, batch 256, 1M steps (the reference's length).
# A GPU recipe: on this 2-core CPU it runs at about the benchmark's state_steps_per_s.
#   viva-train --config_path=recipes/icvf_antmaze.yaml --dataset.root=R --output_dir=DIR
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
  discount: 0.999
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
steps: 1000000
log_freq: 1000
save_freq: 50000
eval:
  every: 25000
  num_episodes: 8
num_workers: 1
