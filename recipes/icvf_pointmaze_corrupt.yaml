# ICVF on the generated PointMaze data (Medium or Large) with the goal region removed (state x, y, vx, vy),
# sized for about 5 minutes on a 2-core CPU (15,000 steps at ~48 steps/s).
# The method's antmaze settings: monolithic V = MLP(concat[s, s+, z]), 2 heads of [512, 512, 512]
# with LayerNorm, expectile 0.9, Polyak 0.005, goal mix 0.8/0.1/0.1 (here 0.9/0/0.1, below), p_samegoal 0.5,
# intent_sametraj, Adam lr 3e-4 eps 1e-8, batch 256.
# Departures for the CPU budget (PointMaze data is 100 Hz: the median random pair is ~100 steps
# apart, 175 at the 90th percentile):
# - discount 0.99 (the method's antmaze: 0.999, a 1000-step horizon that needs far more steps to
#   propagate than a few minutes of CPU give);
# - Polyak rate 0.02 (the method: 0.005). Measured here on the generated data, Spearman of V with
#   minus the BFS distance over random pairs after 2k / 4k / 6k steps: 0.26 / 0.37 / 0.40 with
#   tau 0.005, 0.67 / 0.61 / 0.54 with tau 0.02;
# - frame_stride 6: one value step is 6 frames (60 ms), so 1 / (1 - 0.99) = 100 value steps cover
#   600 frames, about one crossing of the Large maze (350-600 frames). In-training check on Large
#   after 15k steps (the earlier 150-frame-episode data), Spearman all / removed: 0.662 / 0.808
#   with frame_stride 3, 0.700 / 0.870 with 6; on the current Large data 0.733 / 0.733;
# - no random goals (p_randomgoal 0, its share to trajectory goals). A random goal is never reached
#   by index equality, so it only teaches "far"; measured on the Medium data with frame_stride 3,
#   Spearman (all / removed region) at 1k / 3k / 5k steps: 0.67/0.65, 0.55/0.56, 0.56/0.61 with
#   0.8/0.1/0.1, against 0.67/0.65, 0.65/0.64, 0.70/0.68 with 0.9/0/0.1;
# - precision auto: bf16 autocast where the CPU has AMX / avx512_bf16 (~1.7x faster on an AMX Xeon;
#   the value outputs stay float32), float32 elsewhere (bf16 is emulated there: 60x slower on an AVX2 EPYC);
# - num_workers 0: a state batch costs ~0.2 ms to sample in-process; a worker would compete for
#   the 2 cores.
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
  tau: 0.02
  p_trajgoal: 0.9
  p_randomgoal: 0.0
  p_currgoal: 0.1
  frame_stride: 6
  p_samegoal: 0.5
  intent_sametraj: true
  reward_scale: 1.0
  reward_shift: -1.0
optimizer:
  lr: 3.0e-4
  eps: 1.0e-8
  batch_size: 256
steps: 15000
log_freq: 250
save_freq: 2500
eval:
  every: 2500
  num_episodes: 8
mixed_precision: auto
num_workers: 0
