"""The planner tests' known model: a point mass ``s' = s + gain · dt · a`` driven to a goal, a planner
over it, the planner's input for a batch of states, and an episode run with one policy. Imported by
``test_planner.py`` and ``test_icem.py``; not a test file."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torch import nn

from torchrl_domino.planners import ContextCEMPlanner
from torchrl_domino.transitions import transitions

DIM, H = 2, 4
GOAL = torch.tensor([1.0, -0.5])
DT = 0.1


class PointMass(nn.Module):
    """Known dynamics ``s' = s + gain_k · dt · a`` for head k, in the interface of ContextualDynamics."""

    ensemble_size = 1

    def __init__(self, gains: tuple[float, ...] = (1.0,)) -> None:
        super().__init__()
        self.register_buffer("gains", torch.tensor(gains))

    @property
    def num_heads(self) -> int:
        return len(self.gains)

    def predict_delta(self, obs, action, context=None):
        delta = DT * action[..., None, None, :] * self.gains[:, None]  # [*, 1, K, o]
        return delta, torch.zeros_like(delta)


def distance_reward(obs, action, next_obs):
    return -(next_obs - GOAL).norm(dim=-1)


def make_planner(
    model=None, reward_fn=distance_reward, act_dim: int = DIM, seed: int = 0, **kwargs
) -> ContextCEMPlanner:
    defaults = {"horizon": 10, "population": 100, "num_elites": 20, "iterations": 4}
    return ContextCEMPlanner(
        model or PointMass(),
        reward_fn,
        action_low=-torch.ones(act_dim),
        action_high=torch.ones(act_dim),
        generator=torch.Generator().manual_seed(seed),
        **{**defaults, **kwargs},
    )


def state_td(obs: torch.Tensor, history: torch.Tensor | None = None, mask=None) -> TensorDict:
    batch = obs.shape[0]
    if history is None:
        history = torch.zeros(batch, H, 3 * DIM)
        mask = torch.zeros(batch, H, dtype=torch.bool)
    return TensorDict({"observation": obs, "history": history, "history_mask": mask}, [batch])


def run_episode(policy, steps: int = 40) -> tuple[torch.Tensor, float]:
    obs = torch.zeros(1, DIM)
    history = torch.zeros(1, H, 3 * DIM)
    mask = torch.zeros(1, H, dtype=torch.bool)
    total = 0.0
    for _ in range(steps):
        action = policy(state_td(obs, history, mask))["action"]
        assert ((action >= -1) & (action <= 1)).all()
        nxt = obs + DT * action
        total += float(distance_reward(obs, action, nxt))
        transition = transitions(obs, action, nxt)[:, None]
        history = torch.cat([history[:, 1:], transition], 1)
        mask = torch.cat([mask[:, 1:], torch.ones(1, 1, dtype=torch.bool)], 1)
        obs = nxt
    return obs, total
