"""Model-free PPO with a frozen context encoder (Algorithm 2): the trainer, an update's parts, the return
scaler, and where the encoder comes from. ``PPOTrainer`` is exported by :mod:`torchrl_domino.training`."""
