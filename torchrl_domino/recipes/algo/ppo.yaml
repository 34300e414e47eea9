# @package _global_
# Model-free training, Algorithm 2 (torchrl_domino.training.PPOTrainer): PPO on pi(a | s, c) with a
# frozen context encoder (App. D.2). The budget group sets total_frames and eval_every.
defaults:
  - _schema_ppo
  - _self_

env:
  # Full episodes, as Table 1 reports returns: the env's registered length (200 for Pendulum, 500 for
  # CartPole and Hopper, 1000 for the other MuJoCo envs), not the model-based recipe's 200 steps.
  episode_len: ${domino_registered_episode_len:${env.env_id}}
algo:
  _target_: torchrl_domino.training.PPOTrainer
  _partial_: true
  total_frames: 500000       # paper: 0.5M on CartPole and Pendulum, 5M on the MuJoCo envs
  rollout_len: 200           # steps per env per update (App. D.2)
  epochs: 8                  # passes per update (App. D.2)
  minibatches: 4             # minibatches per pass (App. D.2)
  lr: 5.0e-4                 # Adam (App. D.2)
  gamma: 0.99
  lmbda: 0.95
  entropy_coeff: 0.01
  loss: klpen                # klpen: the KL penalty of Algorithm 2; clip: ClipPPOLoss
  hidden_sizes: [64, 64]     # actor and critic MLPs (tanh)
  max_grad_norm: 0.5
  # Not in App. D.2, but in the PPO implementations its settings come from (baselines' VecNormalize):
  # the policy's and critic's input [s, c] standardised by running statistics, and the rewards the update
  # learns from divided by the running std of the discounted return. docs/results.md ("Why PPO could not
  # use the oracle") measures runs with and without them.
  normalize_inputs: true
  scale_rewards: true
  eval_every: 10000          # frames between evaluations (App. D.2)
  eval_train_settings: 8     # a full evaluation: 8 train settings and every test one
  eval_test_settings: null
  # Most evaluations are interim, on 2 train + 4 test of those settings; every 10th and the last 5 are
  # full, and the tables read full ones only (training/ppo/evaluation_schedule.py). On HalfCheetah this
  # cuts evaluation from 2.4x the env steps trained on to 0.8x. full_eval_every: 1 evaluates every setting
  # every time, the paper's schedule to the letter.
  interim_eval_train_settings: 2
  interim_eval_test_settings: 4
  full_eval_every: 10
  full_eval_last: 5          # the tables' "last 5 evals"
# The pre-training stage, used with a trainable encoder (set, mlp): fits the loss preset's encoder on
# random episodes of the train settings before PPO starts (encoder=<run_dir> loads one instead,
# encoder=none skips it).
pretrain:
  _target_: torchrl_domino.training.EncoderPretraining
  episodes: 20
  epochs: 50
  lr: 1.0e-3
  batch_size: 128
  num_negatives: 15
  future_len: 5
  episodes_per_setting: 2  # settings drawn without replacement, two episodes each: positives, negatives
  min_history: 0           # anchors from an episode's first step on, as the policy sees them
