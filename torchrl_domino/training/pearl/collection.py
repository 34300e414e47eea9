"""PEARL's data schedule (official code, ``rl_algorithm.py``): which settings are collected, with which
z, into which buffer; and the context sets drawn from a setting's recent data."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor
from tqdm import tqdm

from domino_envs import ConfounderSpace
from torchrl_domino import keys
from torchrl_domino.data.setting_replay import SettingReplay
from torchrl_domino.modules.pearl_context import CONTEXT_SET, CONTEXT_SET_MASK, Z_LOC, Z_VAR, FixedLatent
from torchrl_domino.transforms import schedule_settings
from torchrl_domino.transitions import transitions

# What a stored step keeps: the transition, its reward and ends, and its setting.
STORED = (
    keys.OBSERVATION,
    keys.ACTION,
    keys.SETTING_ID,
    ("next", keys.OBSERVATION),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
)


def episodes_for(steps: int, episode_len: int) -> int:
    """PEARL's step counts in whole episodes of our envs: ``ceil(steps / episode_len)``."""
    return math.ceil(steps / episode_len)


def initial_pool_steps(num_settings: int, copies: int, episodes: int, episode_len: int) -> int:
    """Steps of PEARL's initial pool: ``episodes`` in each of ``num_settings`` training settings, the
    settings padded to a multiple of the env's ``copies`` (see :meth:`PEARLCollection.initial`)."""
    return math.ceil(num_settings / copies) * copies * episodes * episode_len


class PEARLCollection:
    """Collects PEARL's data into a :class:`~torchrl_domino.data.SettingReplay`.

    Args:
        env: a batched env of ``tasks_per_iteration`` copies (``DominoEnvFactory.planning_env``), each
            given one setting per collection through ``schedule_settings``.
        actor: π(a | s, z), reading z as ``context`` ``[E, 1, d]``.
        inference: q_φ (``make_pearl_inference``).
        replay: where the steps go.
        space: the env's confounder space (setting ids).
        train_settings: the settings PEARL trains on (its training tasks).
        episode_len: steps per trajectory.
        embedding_batch_size: context transitions per setting.
        generator: draws the settings and the context transitions.
    """

    def __init__(
        self,
        env: EnvBase,
        actor: ProbabilisticActor,
        inference: TensorDictModule,
        replay: SettingReplay,
        space: ConfounderSpace,
        train_settings: Sequence[dict],
        episode_len: int,
        embedding_batch_size: int,
        generator: torch.Generator,
    ) -> None:
        self.env, self.actor, self.inference, self.replay = env, actor, inference, replay
        self.space, self.episode_len = space, episode_len
        self.embedding_batch_size, self.generator = embedding_batch_size, generator
        self.copies = max(env.batch_size.numel(), 1)
        self.train_settings = list(train_settings)

    def context(self, setting_ids: torch.Tensor) -> TensorDictBase:
        """``[T]``: ``context_set`` ``[T, K, D]`` of ``K = embedding_batch_size`` recent transitions
        ``(s, a, s' − s)`` of each setting, and its all-True mask."""
        steps = self.replay.sample(setting_ids, self.embedding_batch_size, self.generator, recent=True)
        context = transitions(steps[keys.OBSERVATION], steps[keys.ACTION], steps["next", keys.OBSERVATION])
        mask = torch.ones(context.shape[:-1], dtype=torch.bool)
        return TensorDict({CONTEXT_SET: context, CONTEXT_SET_MASK: mask}, batch_size=setting_ids.shape)

    @torch.no_grad()
    def posterior_sample(self, setting_ids: torch.Tensor) -> torch.Tensor:
        """z ~ q(z | c) ``[T, 1, d]``, c: a fresh context of each setting's recent data."""
        posterior = self.inference(self.context(setting_ids))
        loc, var = posterior.get(Z_LOC), posterior.get(Z_VAR)
        return torch.distributions.Normal(loc, var.sqrt()).sample().unsqueeze(-2)

    def collect(self, settings: Sequence[dict], episodes: int, posterior: bool, for_context: bool) -> int:
        """``episodes`` trajectories in each of ``settings`` (one per env copy), a fresh z for each:
        from the prior, or (``posterior``) from q(z | c) over the setting's recent data. Returns the
        steps collected."""
        schedule_settings(self.env, settings)
        ids = torch.tensor([self.space.setting_id(s) for s in settings])
        latent_dim = self.inference.module.latent_dim
        frames = 0
        for _ in range(episodes):
            z = self.posterior_sample(ids) if posterior else torch.randn(len(settings), 1, latent_dim)
            latent = TensorDictModule(FixedLatent(z), in_keys=[keys.OBSERVATION], out_keys=[keys.CONTEXT])
            with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
                rollout = self.env.rollout(
                    self.episode_len, TensorDictSequential(latent, self.actor), break_when_any_done=False
                )
            steps = rollout.select(*STORED)
            for copy in range(steps.shape[0]):
                self.replay.add(steps[copy], int(steps[copy, 0][keys.SETTING_ID]), recent=for_context)
            frames += steps.numel()
        return frames

    def initial(self, episodes: int, progress: bool) -> int:
        """PEARL's initial pool: ``episodes`` in every training setting with z from the prior (the last
        group padded with the first settings, so every env copy has one). Returns the steps."""
        settings = list(self.train_settings)
        settings += settings[: (-len(settings)) % self.copies]
        groups = range(0, len(settings), self.copies)
        return sum(
            self.collect(settings[start : start + self.copies], episodes, posterior=False, for_context=True)
            for start in tqdm(groups, desc="PEARL initial data", disable=not progress)
        )

    def iteration(self, prior_episodes: int, posterior_episodes: int) -> int:
        """One iteration's collection: ``copies`` settings drawn at random, their recent data cleared,
        then ``prior_episodes`` with z from the prior (RL and context data) and ``posterior_episodes``
        with z from the posterior (RL data only). Returns the steps."""
        picks = torch.randint(len(self.train_settings), (self.copies,), generator=self.generator)
        settings = [self.train_settings[i] for i in picks.tolist()]
        for setting in settings:
            self.replay.clear_recent(self.space.setting_id(setting))
        frames = self.collect(settings, prior_episodes, posterior=False, for_context=True)
        if posterior_episodes:
            frames += self.collect(settings, posterior_episodes, posterior=True, for_context=False)
        return frames
