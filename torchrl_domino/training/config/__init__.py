"""The recipes' config: the groups, the OmegaConf resolvers, the schemas (Hydra's ConfigStore) and the
one-line checks of overrides. Nothing here imports a trainer at import time, so reading a run summary
(:mod:`torchrl_domino.reporting.run_summaries`, which needs :data:`groups.GROUPS`) stays light."""
