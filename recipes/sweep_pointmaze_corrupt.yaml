# The maze claim: ViVa in both reward forms, RLPD, SAC and JSRL on PointMaze-Large with the
# goal region removed from the prior data (recipes/rl_pointmaze_corrupt.yaml), 5 seeds (the paper's count).
# Seeds 1-5 are reported; seed 0 is the tuning seed (beta 3 of the potential form was chosen on it) and
# is not in the table.
#   viva-sweep --config_path=recipes/sweep_pointmaze_corrupt.yaml      # -> results/pointmaze_corrupt/
# Needs the prior data and a value (docs/training.md "The maze benchmark"). Every run also evaluates the final learner
# from 5 start cells spread over the maze (final_multistart_success in its metrics.json).
recipe: recipes/rl_pointmaze_corrupt.yaml
methods: [viva, viva_value, rlpd, sac, jsrl]
seeds: [1, 2, 3, 4, 5]
parallel: 2
threads_per_run: 1
overrides: [--final_eval_starts=5]
variants:
  # viva: the recipe's potential form, beta 3 (the paper's appendix ablation).
  # viva_value: the paper's main form as the method's own AntMaze code writes it,
  # (r + beta * V(s', g)) * 10 - 1. Its beta 0.001 goes with a value of discount 0.999, whose values span
  # about 1 / (1 - 0.999) = 1000; this recipe's value has discount 0.99 (span about 100), so beta is
  # 0.001 * 1000 / 100 = 0.01 to give the bonus the same size relative to the reward. Not tuned.
  viva_value: [--method=viva, --reward_form=value, --value_of=next_state, --beta=0.01, --reward_scale=10]
  # The method's AntMaze RLPD settings (rlpd.md: UTD 20, K = 1 critic subset, no entropy backup, 3 x 256, training
  # from step 5,000), for viva and rlpd on 2 seeds, to show whether the CPU-sized settings change the ranking
  # (issue 25); about 5x a run's updates here (60,000 against 14,000):
  #   viva-sweep --config_path=recipes/sweep_pointmaze_corrupt.yaml --methods='[viva_antmaze,rlpd_antmaze]' --seeds='[1,2]'
  viva_antmaze: [--method=viva, --agent.utd_ratio=20, --agent.critic_subset=1, --agent.backup_entropy=false,
                 "--agent.hidden_dims=[256,256,256]", --start_training=5000]
  rlpd_antmaze: [--method=rlpd, --agent.utd_ratio=20, --agent.critic_subset=1, --agent.backup_entropy=false,
                 "--agent.hidden_dims=[256,256,256]", --start_training=5000]
