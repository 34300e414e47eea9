# Model-based training, Algorithm 1 (torchrl_domino.training.ModelBasedTrainer). The budget group sets
# the sizes; these are the paper's (App. D.1).
defaults:
  - _schema_mb
  - _self_

_target_: torchrl_domino.training.ModelBasedTrainer
_partial_: true
iterations: 10
trajectories_per_iteration: 10
epochs: 50                 # passes over the replay buffer per iteration
batch_size: 128
lr: 1.0e-4
compute_dtype: null        # "bfloat16": the update under autocast, 1.06-1.25x on bf16 CPUs (docs/performance.md)
dynamics_weight_decays: [] # per-layer L2 on the dynamics' weights, input layer first, the last for the rest
encoder_weight_decays: []  # the same on the context encoder's; [] none (the appendix), budget=official: the code's
num_negatives: 15          # K - 1 negatives of each InfoNCE term
future_len: 5              # H_future: steps of the prediction loss
episodes_per_setting: 2    # episodes per drawn setting (drawn without replacement): same-setting positives
min_history: 0             # anchors from an episode's first step on (masked histories); 10: the paper's rule
eval_train_settings: 8     # train settings evaluated, spread evenly (null: all)
eval_test_settings: null   # test settings evaluated (null: all of them)
interim_eval_train_settings: 2  # before the last iteration (null: as at the last): evaluation plans
interim_eval_test_settings: 4   # every setting's episode, and 24 settings cost more than collecting
prediction_horizon: 5      # steps of the multi-step prediction error
eval_episode_len: null     # steps of an evaluation episode (null: env.episode_len, as collected)
collect_chunk: 50          # steps per env and collector batch
