"""A recipe's context model: :func:`~torchrl_domino.objectives.presets.build_context_model` as its
``loss``, ``encoder`` and ``dynamics`` nodes configure it (Hydra's ``instantiate``), sized for an env.

Every trainer builds its model here: the model-based trainer, PPO's encoder pre-training, and a
finished run's encoder reloaded for PPO (``algo=ppo encoder=<run_dir>``).
"""

from __future__ import annotations

from typing import Protocol

from hydra.utils import instantiate
from omegaconf import DictConfig

from domino_envs import ConfounderSpace
from torchrl_domino.objectives.presets import ContextModel


class EnvSizes(Protocol):
    """What the builder reads of an env (:class:`torchrl_domino.training.envs.EnvInfo` has it)."""

    obs_dim: int
    act_dim: int
    confounder_space: ConfounderSpace


def build_context_model_from_config(cfg: DictConfig, info: EnvSizes) -> ContextModel:
    """The ``loss`` preset with the ``encoder`` and ``dynamics`` of ``cfg``, sized for ``info``'s env."""
    return instantiate(cfg.loss)(
        obs_dim=info.obs_dim,
        act_dim=info.act_dim,
        num_confounders=len(info.confounder_space.names),
        encoder_factory=instantiate(cfg.encoder, _convert_="all"),
        dynamics_factory=instantiate(cfg.dynamics, _convert_="all"),
    )
