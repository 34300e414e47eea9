"""The oracle context: the true confounders, the ceiling a learned context is measured against."""

from __future__ import annotations

import gymnasium as gym
import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor, nn

import domino_envs
from torchrl_domino import keys


def _confounder_space(env_id: str) -> domino_envs.ConfounderSpace:
    env = gym.make(domino_envs.check_env_id(env_id))
    space = env.unwrapped.confounder_space
    env.close()
    return space


class ConfounderScaling(nn.Module):
    """``u [*, n] -> [*, 1, n]``: each confounder mapped linearly so the train range is ``[−1, 1]``
    (test values fall outside it, as they should)."""

    def __init__(self, low: Tensor, high: Tensor) -> None:
        super().__init__()
        span = (high - low).clamp_min(1e-6)
        self.register_buffer("center", (high + low) / 2)
        self.register_buffer("half_span", span / 2)

    def forward(self, confounders: Tensor) -> Tensor:
        return ((confounders - self.center) / self.half_span).unsqueeze(-2)


class OracleContextEncoder(TensorDictModule):
    """Reads ``confounders`` (what :class:`~torchrl_domino.transforms.ConfounderSampler` writes, never
    shown to a learned encoder) and writes ``context`` ``[*, 1, n]``, scaled to the train range.

    It enters wherever a learned context would (the dynamics' input, the planner, the PPO policy), so
    ``recipe=mb_oracle`` / ``ppo_oracle`` bound what any context can buy; ``none`` is the floor. It has
    no parameters and no ``fit_normalizer``: nothing to train.

    Args:
        obs_dim, act_dim: unused; the recipe's encoder factory passes them to every encoder.
        num_contexts: must be 1 (one context vector holding every confounder).
        env_id: the ``domino_envs`` id whose train ranges scale the confounders.
        confounders_key, context_key: the keys read and written.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        num_contexts: int = 1,
        env_id: str = "domino_envs/Pendulum-m-l-v0",
        confounders_key: NestedKey = keys.CONFOUNDERS,
        context_key: NestedKey = keys.CONTEXT,
        **unused: object,
    ) -> None:
        if num_contexts != 1:
            raise ValueError(
                f"OracleContextEncoder writes one context vector; got num_contexts={num_contexts}"
            )
        space = _confounder_space(env_id)
        low = torch.tensor([min(space.train[name]) for name in space.names], dtype=torch.float32)
        high = torch.tensor([max(space.train[name]) for name in space.names], dtype=torch.float32)
        super().__init__(ConfounderScaling(low, high), in_keys=[confounders_key], out_keys=[context_key])
        self.env_id = env_id
        self.num_contexts = 1
        self.context_dim = len(space.names)
