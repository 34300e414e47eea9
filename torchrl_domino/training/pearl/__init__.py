"""PEARL (docs/pearl.md): the trainer and its collection schedule. ``PEARLTrainer`` is exported by
:mod:`torchrl_domino.training`."""
