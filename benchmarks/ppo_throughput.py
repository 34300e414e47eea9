"""Env steps per second of a PPO run's collection and evaluation: ours, the pipeline before it, and the
physics floor, side by side in one run.

The three contenders run the same policy network (the PPO+DOMINO actor, and the frozen set encoder
that writes its context) on the same env:

* **vector (ours)**: what ``PPOTrainer`` runs. Collection: a TorchRL ``Collector`` over the
  ``env.num_envs`` copies of one vector env (gymnasium ``SyncVectorEnv`` in this process, TorchRL's
  ``GymWrapper``, ``ConfounderSampler`` → ``DoubleToFloat`` → ``HistoryStack`` → ``ContextTransform`` →
  ``RewardSum``), ``rollout_len`` steps per copy. Evaluation: ``PPOTrainer.evaluate_policy``, one
  episode of the deterministic policy in every evaluated setting, each a copy of one vector env.
* **batched envs (before)**: the pipeline up to commit 495c711. Collection: a ``ParallelEnv`` of
  ``num_envs`` single envs (a process each) with ``ContextTransform`` and ``RewardSum`` on top.
  Evaluation: a ``SerialEnv`` of one single env per setting.
* **gymnasium (floor)**: a hand-written loop over the same gymnasium envs: the confounders set per
  episode, the history kept in numpy, the encoder's and the actor's ``nn.Module`` called on plain
  tensors (one call per step for all copies), the TanhNormal sample and its log-probability written
  out. No TorchRL, no tensordict.

Each round also times one PPO update (GAE, 8 epochs × 4 minibatches) on a collected batch, per frame:
the same code in both pipelines, shown so that ``--num-envs`` (frames per update) can be weighed.

Rounds interleave the contenders (one rollout of ``rollout_len`` steps per copy, then one evaluation,
each), so machine noise hits them alike; each reports its median. A run's mix is the paper's: every
``eval_every`` = 10,000 collected frames, one evaluation of ``len(settings) × episode_len`` steps. The
last lines: ``ratio_vs_before=`` (the before pipeline's seconds for that mix / ours) and
``ratio_vs_gymnasium=`` (the floor's seconds for that mix / ours: 1.0 would mean TorchRL and our
transforms cost nothing).

    python benchmarks/ppo_throughput.py                          # Pendulum, ~2 min on 2 cores
    python benchmarks/ppo_throughput.py --env halfcheetah_m_d    # 1000-step episodes, ~6 min
    python benchmarks/ppo_throughput.py --quick
    python benchmarks/ppo_throughput.py --quick --num-envs 16     # more copies: fewer updates per frame
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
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
from torchrl_domino.utils.machine import machine_header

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
    settings = trainer._train_settings + trainer._test_settings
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
        trainer._env_built(),
        trainer.actor,
        frames_per_batch=trainer.frames_per_batch,
        total_frames=trainer.frames_per_batch,
        auto_register_policy_transforms=False,
    )
    batch = next(iter(collector))
    collector.shutdown(close_env=False)

    def run() -> float:
        start = time.perf_counter()
        trainer._update(batch.clone())
        return time.perf_counter() - start

    return run


def evaluation_round(trainer: PPOTrainer, env) -> Callable[[], float]:
    def run() -> float:
        start = time.perf_counter()
        trainer.evaluate_policy(env, trainer.actor, trainer._train_settings, trainer._test_settings)
        return time.perf_counter() - start

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="pendulum_m_l", help="a recipe env name (recipes/env/)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1: as two runs side by side)")
    parser.add_argument(
        "--num-envs", type=int, default=2, help="copies collecting at once (env.num_envs; the recipes' 2)"
    )
    parser.add_argument("--quick", action="store_true", help="2 rounds")
    args = parser.parse_args()
    if args.quick:
        args.rounds = 2
    torch.set_num_threads(args.threads)
    print(machine_header())
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = build_ppo_trainer(args.env, Path(run_dir), args.num_envs)
        factory = trainer.env_factory
        rollout_len = trainer.frames_per_batch // factory.num_envs
        settings = trainer._train_settings + trainer._test_settings
        eval_steps = len(settings) * factory.episode_len
        print(
            f"{factory.env_id}: {factory.num_envs} envs x {rollout_len} steps a rollout; evaluation "
            f"{len(settings)} settings x {factory.episode_len} steps; torch threads {torch.get_num_threads()}"
        )
        vector_eval = trainer._evaluation_env_built()
        serial_eval = before_evaluation_env(trainer)
        parallel = before_collection_env(trainer)
        floor_collect = GymnasiumLoop(trainer, None, seed=0)
        floor_eval = GymnasiumLoop(trainer, settings, seed=1)
        contenders = {
            ("collection", "vector (ours)"): collector_round(
                trainer._env_built(), trainer.actor, trainer.frames_per_batch
            ),
            ("collection", "batched envs (before)"): collector_round(
                parallel, trainer.actor, trainer.frames_per_batch
            ),
            ("collection", "gymnasium (floor)"): partial(floor_collect.run, rollout_len),
            ("evaluation", "vector (ours)"): evaluation_round(trainer, vector_eval),
            ("evaluation", "batched envs (before)"): evaluation_round(trainer, serial_eval),
            ("evaluation", "gymnasium (floor)"): partial(floor_eval.run, factory.episode_len, True),
            ("update", "vector (ours)"): update_round(trainer),  # the same code before and after
        }
        times: dict[tuple[str, str], list[float]] = {key: [] for key in contenders}
        for _ in range(args.rounds):
            for key, run in contenders.items():
                times[key].append(run())
        parallel.close()
        serial_eval.close()
        trainer.close()

    frames = trainer.frames_per_batch
    steps = {"collection": frames, "evaluation": eval_steps, "update": frames}
    per_step = {key: statistics.median(t) / steps[key[0]] for key, t in times.items()}
    print("\n| part | contender | env steps/s | µs/step |\n|---|---|---|---|")  # update: per frame
    for (part, name), seconds in per_step.items():
        print(f"| {part} | {name} | {1 / seconds:.0f} | {seconds * 1e6:.0f} |")

    def mix_seconds(name: str) -> float:
        """Seconds per EVAL_EVERY collected frames and one evaluation."""
        return EVAL_EVERY * per_step["collection", name] + eval_steps * per_step["evaluation", name]

    ours = mix_seconds("vector (ours)")
    print(
        f"\nper {EVAL_EVERY} frames and one evaluation: ours {ours:.1f} s, before "
        f"{mix_seconds('batched envs (before)'):.1f} s, floor {mix_seconds('gymnasium (floor)'):.1f} s"
    )
    print(f"ratio_vs_before={mix_seconds('batched envs (before)') / ours:.2f}")
    print(f"ratio_vs_gymnasium={mix_seconds('gymnasium (floor)') / ours:.2f}")


if __name__ == "__main__":
    main()
