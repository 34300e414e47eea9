"""The sampler tests' synthetic data: trajectories whose steps say which stored step they are, and a
seeded ContextBatchSampler of the tests' sizes. Imported by ``test_context_batch_sampler.py`` and
``test_shared_factors.py``; not a test file."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from tensordict.utils import unravel_key

from torchrl_domino import keys
from torchrl_domino.data import ContextBatchSampler

H, F, K1 = 4, 3, 5  # history_len, future_len, num_negatives (= K − 1)


def make_traj(
    traj_id: int, length: int, setting: int, first_time: int = 0, traj_key=keys.TRAJ_IDS, **key_names
) -> TensorDict:
    """One trajectory whose observation is ``(traj id, time)`` and action ``1000·id + time``.

    So every gathered slot says exactly which stored step it came from, and ``s' − s = (0, 1)``.
    """
    obs_key = key_names.get("observation_key", keys.OBSERVATION)
    time = torch.arange(first_time, first_time + length, dtype=torch.float64)
    obs = torch.stack([torch.full_like(time, traj_id), time], -1)
    next_key = unravel_key(("next", obs_key))
    return TensorDict(
        {
            obs_key: obs,
            next_key: obs + torch.tensor([0.0, 1.0], dtype=torch.float64),
            key_names.get("action_key", keys.ACTION): (1000 * traj_id + time).float().unsqueeze(-1),
            traj_key: torch.full((length,), traj_id),
            key_names.get("setting_key", keys.SETTING_ID): torch.full((length,), setting),
            keys.CONFOUNDERS: torch.tensor([setting, -setting], dtype=torch.float32).expand(length, 2),
        },
        batch_size=[length],
    )


def make_sampler(buffer, seed: int | None = 0, **kwargs) -> ContextBatchSampler:
    kwargs = {
        "history_len": H,
        "future_len": F,
        "num_negatives": K1,
        "batch_size": 64,
        "min_history": H,
        **kwargs,
    }
    generator = None if seed is None else torch.Generator().manual_seed(seed)
    return ContextBatchSampler(buffer, generator=generator, **kwargs)
