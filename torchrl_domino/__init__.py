"""torchrl_domino: DOMINO (NeurIPS 2022) as TorchRL components.

Importing it also registers the ``domino_envs`` gymnasium environments.
"""

import domino_envs  # noqa: F401  (registers the gymnasium ids)

__version__ = "0.1.0"
