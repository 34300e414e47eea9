"""Collecting trajectories for a replay buffer through TorchRL ``Collector``s: one for a one-off
collection (:func:`collect_steps`), one for all the iterations of a run (:class:`IterationCollector`)."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, TrajCounter, TransformedEnv
from tqdm import tqdm

from domino_envs import ConfounderSpace
from torchrl_domino import keys
from torchrl_domino.transforms import draw_schedule, schedule_settings

# Keys the env writes for the policy that the buffer does not need: the sampler rebuilds histories
# from the stored steps, so storing them would only multiply memory by H.
NOT_STORED = (keys.HISTORY, keys.HISTORY_MASK, ("next", keys.HISTORY), ("next", keys.HISTORY_MASK))
# TrajCounter's output. Its key must sit beside the done key (at the root) and has the done shape
# [*B, 1]; the sampler reads one id per step under keys.TRAJ_IDS, so the ids are stored there, [*B].
TRAJ_COUNT = "traj_count"


def _gather(
    batches: Iterator[TensorDictBase], frames: int, description: str, progress: bool
) -> TensorDictBase:
    """``frames`` steps from collector batches ``[B, T]``, joined in time env by env and flattened
    to ``[frames]``: every trajectory is contiguous in storage (what ``SliceSampler`` needs)."""
    gathered, count = [], 0
    with tqdm(total=frames, desc=description, disable=not progress, leave=False) as bar:
        while count < frames:
            batch = next(batches)
            gathered.append(batch.exclude(*NOT_STORED))
            count += batch.numel()
            bar.update(batch.numel())
    return torch.cat(gathered, dim=gathered[0].batch_dims - 1).reshape(-1)


def collect_steps(
    env: EnvBase,
    policy: Callable[[TensorDictBase], TensorDictBase],
    frames: int,
    steps_per_env: int,
    description: str = "collecting",
    progress: bool = True,
) -> TensorDictBase:
    """``frames`` env steps as flat stored steps ``[frames]``, trajectories contiguous and numbered
    from 0: a one-off collection (a run's iterations use :class:`IterationCollector`).

    A ``Collector`` gathers them in batches of ``steps_per_env`` steps per env (the progress bar's
    granularity); its ``("collector", "traj_ids")`` are the ids, shifted to start at 0.
    """
    num_envs = max(env.batch_size.numel(), 1)
    collector = Collector(
        env,
        policy,
        frames_per_batch=steps_per_env * num_envs,
        total_frames=frames,
        auto_register_policy_transforms=False,  # the planner reads episode starts from history_mask
    )
    data = _gather(iter(collector), frames, description, progress)
    collector.shutdown(close_env=False)
    traj_ids = data.get(keys.TRAJ_IDS)
    data.set(keys.TRAJ_IDS, traj_ids - traj_ids.min())
    return data


class IterationCollector:
    """Algorithm 1's collection: one TorchRL ``Collector`` for every iteration of a run, each
    iteration exactly one episode of ``episode_len`` steps per env, started afresh.

    Args:
        env: the batched collection env, ``batch_size == [B]``: one env per trajectory of an iteration
            (:meth:`~torchrl_domino.training.DominoEnvFactory.planning_env`). A ``TrajCounter`` is
            appended to it: it numbers every episode of every env across iterations, and its count is
            :attr:`traj_count` (what a checkpoint keeps, so a resumed run numbers on).
        policy: the planner; the collector's first ``random_frames`` frames take uniform random
            actions instead (``init_random_frames``: iteration 0, on an untrained model).
        space, episodes_per_setting: :func:`schedule_collection`'s settings of each iteration.
        episode_len: steps per episode.
        steps_per_env: steps per env of a collector batch (the progress bar's granularity); it must
            divide ``episode_len``, so that batches never straddle two iterations.
        traj_count: the counter's start (a resumed run's checkpointed count).

    Each :meth:`collect` seeds the env, schedules its settings, then starts every env afresh: the
    collector's construction resets them in the first call of a process, ``Collector.reset()`` in the
    others. The reset that ``step_and_maybe_reset`` makes after an iteration's last step came before
    the next seed and schedule, so that episode is dropped unstored (its ids too: stored ids rise by
    ``2·B`` per iteration). A process that starts at any iteration thus collects what an
    uninterrupted run collects there. ``reset_at_each_iter=True`` would reset every *batch*, cutting
    episodes at ``steps_per_env``.
    """

    def __init__(
        self,
        env: EnvBase,
        policy: Callable[[TensorDictBase], TensorDictBase],
        space: ConfounderSpace,
        episodes_per_setting: int,
        episode_len: int,
        steps_per_env: int,
        random_frames: int = 0,
        traj_count: int = 0,
    ) -> None:
        if episode_len % steps_per_env:
            raise ValueError(f"steps_per_env={steps_per_env} must divide episode_len={episode_len}")
        self._counter = TrajCounter(TRAJ_COUNT)
        # auto_unwrap: make_env's env is a TransformedEnv; the counter goes after its transforms, in one
        # flat Compose (its transforms cloned, so ``env`` itself is left as it was).
        self.env = TransformedEnv(env, self._counter, auto_unwrap=True)
        self._counter.load_state_dict({"traj_count": traj_count})
        self.policy, self.space, self.episodes_per_setting = policy, space, episodes_per_setting
        self.num_envs = max(env.batch_size.numel(), 1)
        self.frames_per_iteration = self.num_envs * episode_len
        self.frames_per_batch = self.num_envs * steps_per_env
        self.random_frames = random_frames
        self._collector: Collector | None = None
        self._batches: Iterator[TensorDictBase] | None = None

    @property
    def traj_count(self) -> int:
        """The id the next episode gets: episodes started so far, the dropped ones included."""
        return self._counter.state_dict()["traj_count"]

    def collect(self, seed: int, description: str = "collecting", progress: bool = True) -> TensorDictBase:
        """One iteration: ``B`` episodes under :func:`schedule_collection`'s settings for ``seed``,
        as flat stored steps ``[B·episode_len]`` with ``keys.TRAJ_IDS`` from the ``TrajCounter``."""
        self.env.set_seed(seed)
        schedule_collection(self.env, self.space, self.num_envs, self.episodes_per_setting, seed=seed)
        if self._collector is None or self._batches is None:
            self._collector = self._build()  # resets every env
            self._batches = iter(self._collector)
        else:
            self._collector.reset()
        data = _gather(self._batches, self.frames_per_iteration, description, progress)
        data.set(keys.TRAJ_IDS, data.get(TRAJ_COUNT).squeeze(-1))
        return data.exclude(TRAJ_COUNT, ("next", TRAJ_COUNT))

    def _build(self) -> Collector:
        return Collector(
            self.env,
            self.policy,
            frames_per_batch=self.frames_per_batch,
            total_frames=-1,  # as many iterations as the run asks for
            init_random_frames=self.random_frames or None,
            auto_register_policy_transforms=False,  # the planner reads episode starts from history_mask
            # Not the collector's own ("collector", "traj_ids"): those restart at 0 in a resumed process.
            track_traj_ids=False,
            # Without preallocated buffers the collector reads the planner's output keys from its
            # out_keys instead of calling it once at construction, which would draw from the planner's
            # generator at a different point in a resumed run than in an uninterrupted one.
            use_buffers=False,
        )

    def close(self) -> None:
        """Shuts the collector down and closes the env."""
        if self._collector is not None:
            self._collector.shutdown(close_env=False)
            self._collector = self._batches = None
        if not self.env.is_closed:
            self.env.close()


def collection_scalars(data: TensorDictBase) -> dict[str, float]:
    """The collected steps' ``collect/reward_per_step`` and ``collect/return_per_episode``."""
    reward = data["next", "reward"]
    episodes = data["next", "done"].sum().clamp_min(1)
    return {
        "collect/reward_per_step": float(reward.mean()),
        "collect/return_per_episode": float(reward.sum() / episodes),
    }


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
