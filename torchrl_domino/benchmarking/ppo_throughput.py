"""A PPO run's collection and evaluation, as timed by ``benchmarks/ppo_throughput.py``: the trainer, the
pipeline before today's vector env, and the physics floor, a hand-written gymnasium loop that acts with
the trainer's own policy (:class:`GymnasiumLoop`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from torchrl.collectors import Collector
from torchrl.envs import Compose, ParallelEnv, RewardSum, SerialEnv, TransformedEnv

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino.train import build_trainer
from torchrl_domino.training import PPOTrainer
from torchrl_domino.training.config.checks import compose_config
from torchrl_domino.training.envs import make_env
from torchrl_domino.transforms import ContextTransform
from torchrl_domino.transitions import transitions_into

EVAL_EVERY = 10_000  # App. D.2: an evaluation every 10,000 collected frames


def build_ppo_trainer(env: str, run_dir: Path, num_envs: int = 2) -> PPOTrainer:
    """A PPO+DOMINO trainer with the paper's PPO settings and ``num_envs`` copies collecting; a short
    encoder pre-training (its weights do not change what a step costs)."""
    cfg = compose_config(
        [
            "recipe=ppo_domino",
            f"env={env}",
            f"env.num_envs={num_envs}",
            "logger=none",
            "progress=false",
            "pretrain.episodes=4",
            "pretrain.epochs=1",
            "pretrain.episodes_per_setting=1",
        ]
    )
    return build_trainer(cfg, run_dir)


# -- the pipeline before the vector env --------------------------------------------------------------
def before_collection_env(trainer: PPOTrainer) -> TransformedEnv:
    factory = trainer.env_factory
    workers = factory.num_envs
    make = partial(make_env, factory.env_id, factory.episode_len, factory.history_len, "train")
    batched = ParallelEnv(
        workers,
        make,
        create_env_kwargs=[{"settings_shard": (i, workers)} for i in range(workers)],
        mp_start_method="fork",
    )
    return TransformedEnv(batched, Compose(ContextTransform(trainer.encoder), RewardSum()))


def before_evaluation_env(trainer: PPOTrainer) -> TransformedEnv:
    factory = trainer.env_factory
    settings = [*trainer.evaluated_settings["train"], *trainer.evaluated_settings["test"]]
    make = partial(make_env, factory.env_id, factory.episode_len, factory.history_len)
    serial = SerialEnv(len(settings), [partial(make, settings=dict(s)) for s in settings])
    return TransformedEnv(serial, ContextTransform(trainer.encoder))


# -- the physics floor ----------------------------------------------------------------------------------
class GymnasiumLoop:
    """``num_envs`` gymnasium envs stepped by hand, the same encoder and actor networks on raw tensors."""

    def __init__(self, trainer: PPOTrainer, settings: list[dict] | None, seed: int) -> None:
        factory = trainer.env_factory
        self.settings = settings  # None: random train settings per episode
        count = len(settings) if settings is not None else factory.num_envs
        self.envs = [gym.make(factory.env_id, max_episode_steps=factory.episode_len) for _ in range(count)]
        self.space = self.envs[0].unwrapped.confounder_space
        self.rng = np.random.default_rng(seed)
        self.encoder = trainer.encoder.module  # ContextEncoderNet: (history, mask) -> context
        self.gaussian = trainer.actor.module[0].module  # (observation, context) -> (loc, scale)
        info = trainer.info
        self.low = torch.tensor(info.action_low)
        self.high = torch.tensor(info.action_high)
        dim = 2 * info.obs_dim + info.act_dim
        self.history = np.zeros((count, factory.history_len, dim), dtype=np.float32)
        self.mask = np.zeros((count, factory.history_len), dtype=bool)
        self.obs = np.stack([self._reset(i, seed + i) for i in range(count)])

    def _reset(self, index: int, seed: int | None = None) -> np.ndarray:
        env = self.envs[index]
        if self.settings is None:
            candidates = self.space.settings("train")
            env.unwrapped.set_confounders(candidates[int(self.rng.integers(len(candidates)))])
        else:
            env.unwrapped.set_confounders(self.settings[index])
        self.history[index] = 0
        self.mask[index] = False
        return env.reset(seed=seed)[0].astype(np.float32)

    @torch.no_grad()
    def _act(self, deterministic: bool) -> tuple[np.ndarray, torch.Tensor]:
        obs = torch.from_numpy(self.obs)
        context = self.encoder(torch.from_numpy(self.history), torch.from_numpy(self.mask))
        loc, scale = self.gaussian(obs, context)
        pre_tanh = loc if deterministic else loc + scale * torch.randn_like(loc)
        squashed = torch.tanh(pre_tanh)
        half_range = (self.high - self.low) / 2
        action = self.low + (squashed + 1) * half_range
        log_prob = (
            -((pre_tanh - loc) ** 2) / (2 * scale**2)
            - scale.log()
            - math.log(math.sqrt(2 * math.pi))
            - torch.log(half_range * (1 - squashed**2) + 1e-6)
        ).sum(-1)
        return action.numpy(), log_prob

    def run(self, steps: int, deterministic: bool = False) -> float:
        """Seconds for ``steps`` steps of every env (each resets when its episode ends)."""
        start = time.perf_counter()
        for _ in range(steps):
            actions, _ = self._act(deterministic)
            for i, env in enumerate(self.envs):
                next_obs, _, terminated, truncated, _ = env.step(actions[i])
                next_obs = next_obs.astype(np.float32)
                self.history[i, :-1] = self.history[i, 1:]
                transitions_into(self.history[i, -1], self.obs[i], actions[i].astype(np.float32), next_obs)
                self.mask[i, :-1] = self.mask[i, 1:]
                self.mask[i, -1] = True
                self.obs[i] = self._reset(i) if terminated or truncated else next_obs
        return time.perf_counter() - start


# -- one round per contender ------------------------------------------------------------------------
def collector_round(env, actor, frames_per_batch: int) -> Callable[[], float]:
    """Seconds for one batch of ``frames_per_batch`` frames from a persistent ``Collector``."""
    collector = Collector(
        env, actor, frames_per_batch=frames_per_batch, total_frames=-1, auto_register_policy_transforms=False
    )
    batches = iter(collector)
    next(batches)  # the first batch pays the reset and the warm-up

    def run() -> float:
        start = time.perf_counter()
        next(batches)
        return time.perf_counter() - start

    return run


def update_round(trainer: PPOTrainer) -> Callable[[], float]:
    """Seconds for one PPO update (GAE, epochs × minibatches of Adam) on one collected batch."""
    collector = Collector(
        trainer.collection_env(),
        trainer.actor,
        frames_per_batch=trainer.frames_per_batch,
        total_frames=trainer.frames_per_batch,
        auto_register_policy_transforms=False,
    )
    batch = next(iter(collector))
    collector.shutdown(close_env=False)

    def run() -> float:
        start = time.perf_counter()
        trainer.update(batch.clone())
        return time.perf_counter() - start

    return run


def evaluation_round(trainer: PPOTrainer, env) -> Callable[[], float]:
    def run() -> float:
        start = time.perf_counter()
        trainer.evaluate_policy(
            env, trainer.actor, trainer.evaluated_settings["train"], trainer.evaluated_settings["test"]
        )
        return time.perf_counter() - start

    return run
