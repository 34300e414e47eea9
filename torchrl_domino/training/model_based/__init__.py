"""Model-based DOMINO (Algorithm 1): the trainer, its budget's checks and evaluation plan, an iteration's
update and evaluation steps. ``ModelBasedTrainer`` is exported by :mod:`torchrl_domino.training`."""
