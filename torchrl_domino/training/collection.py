"""Collecting trajectories for a replay buffer through a TorchRL ``Collector``."""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from tqdm import tqdm

from torchrl_domino import keys

# Keys the env writes for the policy that the buffer does not need: the sampler rebuilds histories
# from the stored steps, so storing them would only multiply memory by H.
NOT_STORED = (keys.HISTORY, keys.HISTORY_MASK, ("next", keys.HISTORY), ("next", keys.HISTORY_MASK))


def collect_steps(
    env: EnvBase,
    policy: Callable[[TensorDictBase], TensorDictBase],
    frames: int,
    steps_per_env: int,
    first_traj_id: int,
    description: str = "collecting",
    progress: bool = True,
) -> TensorDictBase:
    """``frames`` env steps as flat stored steps ``[frames]``, trajectories contiguous and numbered
    from ``first_traj_id``.

    A ``Collector`` gathers them in batches of ``steps_per_env`` steps per env (the progress bar's
    granularity); the batches are joined in time, env by env, so every trajectory is contiguous in
    storage (what ``SliceSampler`` needs), and trajectory ids are shifted to be unique across calls.
    """
    num_envs = max(env.batch_size.numel(), 1)
    collector = Collector(
        env,
        policy,
        frames_per_batch=steps_per_env * num_envs,
        total_frames=frames,
        auto_register_policy_transforms=False,  # the planner reads episode starts from history_mask
    )
    batches = []
    with tqdm(total=frames, desc=description, disable=not progress, leave=False) as bar:
        for batch in collector:
            batches.append(batch.exclude(*NOT_STORED))
            bar.update(batch.numel())
    collector.shutdown(close_env=False)
    data = torch.cat(batches, dim=batches[0].batch_dims - 1).reshape(-1)
    traj_ids = data.get(keys.TRAJ_IDS)
    data.set(keys.TRAJ_IDS, traj_ids - traj_ids.min() + first_traj_id)
    return data
