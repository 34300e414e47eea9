"""Collecting trajectories for a replay buffer through a TorchRL ``Collector``."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from tqdm import tqdm

from domino_envs import ConfounderSpace
from torchrl_domino import keys
from torchrl_domino.transforms import draw_schedule, schedule_settings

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


def schedule_collection(
    env: EnvBase,
    space: ConfounderSpace,
    num_episodes: int,
    episodes_per_setting: int = 1,
    seed: int = 0,
    split: str = "train",
) -> None:
    """The next ``num_episodes`` episodes of ``env`` run under settings of ``split`` drawn without
    replacement, ``episodes_per_setting`` episodes each; the draw repeats with ``seed``.

    Worker ``i`` of ``W`` runs entries ``i, i + W, …`` of the schedule, so with one episode per setting
    no two episodes share a setting (while the split has enough), whichever worker runs them.
    """
    generator = np.random.default_rng([0x5C4ED, seed])
    schedule_settings(env, draw_schedule(space, split, num_episodes, episodes_per_setting, generator))


def check_contrastive_collection(name: str, num_episodes: int, episodes_per_setting: int) -> None:
    """Refuses a collection that cannot give InfoNCE two settings (its negatives need another one)."""
    if num_episodes < 2 * episodes_per_setting:
        raise ValueError(
            f"{name}={num_episodes} must be >= 2 x episodes_per_setting = {2 * episodes_per_setting}: "
            "InfoNCE needs trajectories of at least two settings (presets without InfoNCE need only 1)"
        )
