"""PEARL (Rakelly et al., ICML 2019): off-policy meta-RL with a probabilistic context, the paper's
model-free baseline (Tables 1 and 2), resumable.

Algorithm 1 of PEARL, with the official code's (katerakelly/oyster) collection schedule:

1. before the first iteration, ``initial_steps`` per training setting with z ~ N(0, I);
2. each iteration, ``tasks_per_iteration`` settings drawn at random; each one's recent (encoder) data
   is cleared, then ``prior_steps`` steps with z ~ N(0, I) (stored for both RL and context) and
   ``posterior_steps`` with z ~ q(z | c), c drawn from that recent data, a new z every trajectory
   (stored for RL only); steps are rounded up to whole trajectories of ``env.episode_len``;
3. ``train_steps_per_iteration`` gradient steps of :class:`~torchrl_domino.objectives.PEARLLoss`,
   each on ``meta_batch`` settings: ``embedding_batch_size`` recent steps as context and
   ``batch_size`` RL steps per setting, then a soft update of the target Q-functions (``SoftUpdate``).

Evaluation is zero-shot, on the same settings and footing as PPO's: one episode per setting, the
deterministic policy, z the posterior mean over the episode's transitions so far (prior at t = 0,
:class:`~torchrl_domino.transforms.PEARLPosterior`). A checkpoint (with the replay data) is saved at
every evaluation, a resume point: there the collection envs are reseeded from (seed, frames), so a killed
run resumed from it collects and learns exactly what the uninterrupted run does.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig
from torch import nn
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.objectives import SoftUpdate
from tqdm import tqdm

from torchrl_domino.data.setting_replay import SettingReplay
from torchrl_domino.modules import make_actor
from torchrl_domino.modules.pearl_context import make_pearl_inference, make_pearl_qvalue
from torchrl_domino.objectives.pearl import PEARLLoss
from torchrl_domino.training.context_updater import NonFiniteLossError
from torchrl_domino.training.envs import DominoEnvFactory, check_evaluation_counts
from torchrl_domino.training.evaluation import SettingResult
from torchrl_domino.training.pearl.collection import PEARLCollection, episodes_for, initial_pool_steps
from torchrl_domino.training.run.checkpoint import restore_rng_states, rng_states
from torchrl_domino.training.run.logger import RunLogger, logger_from_config
from torchrl_domino.training.trainer import Trainer
from torchrl_domino.transforms import PEARLPosterior
from torchrl_domino.transitions import transition_dim
from torchrl_domino.utils.checks import (
    check_fractions,
    check_non_negative,
    check_positive_floats,
    check_positive_ints,
)


@dataclass
class PEARLCounters:
    """What a PEARL run has done so far; saved in every checkpoint."""

    frames: int = 0
    iterations: int = 0
    updates: int = 0  # gradient steps
    next_eval_frames: int = 0
    seconds: float = 0.0
    history: list[dict[str, Any]] = field(default_factory=list)  # one entry per evaluation


class PEARLTrainer(Trainer):
    """PEARL: SAC on π(a | s, z), Q(s, a, z) with z ~ q_φ(z | c) (defaults: PEARL's, docs/pearl.md).

    Args:
        env_factory, logger, run_dir, seed, progress: as :class:`~torchrl_domino.training.Trainer`.
        total_frames: env steps of the whole run (paper: the PPO rows' 0.5M / 5M).
        latent_dim: d of z (5). hidden_sizes: actor and Q MLPs (3 × 300).
        encoder_hidden_sizes: q_φ's per-transition MLP (3 × 200).
        meta_batch: settings per gradient step (10). batch_size: RL steps per setting (256).
        embedding_batch_size: context transitions per setting (100).
        tasks_per_iteration: settings collected per iteration (5).
        initial_steps, prior_steps, posterior_steps: steps per setting, as in the module docstring
            (2000, 400, 600).
        train_steps_per_iteration: gradient steps per iteration (4000).
        lr: Adam's learning rate for all networks (3e-4). gamma: 0.99. tau: the target update (0.005).
        reward_scale: 5. kl_weight: β (0.1). alpha: SAC's fixed temperature (1).
        eval_every: frames between evaluations.
        eval_train_settings, eval_test_settings: settings evaluated (``None``: all).
        train_settings: the settings trained on (``None``: the env's whole train split, the recipes').
    """

    kind = "pearl"
    log_step_key = "frames"
    config_groups = ("env", "algo")  # its context is PEARL's own q(z | c)

    def __init__(
        self,
        env_factory: DominoEnvFactory,
        logger: RunLogger | None,
        run_dir: str | Path,
        *,
        seed: int = 0,
        total_frames: int = 500_000,
        latent_dim: int = 5,
        hidden_sizes: Sequence[int] = (300, 300, 300),
        encoder_hidden_sizes: Sequence[int] = (200, 200, 200),
        meta_batch: int = 10,
        batch_size: int = 256,
        embedding_batch_size: int = 100,
        tasks_per_iteration: int = 5,
        initial_steps: int = 2000,
        prior_steps: int = 400,
        posterior_steps: int = 600,
        train_steps_per_iteration: int = 4000,
        lr: float = 3e-4,
        gamma: float = 0.99,
        tau: float = 0.005,
        reward_scale: float = 5.0,
        kl_weight: float = 0.1,
        alpha: float = 1.0,
        eval_every: int = 10_000,
        eval_train_settings: int | None = 8,
        eval_test_settings: int | None = None,
        progress: bool = True,
        train_settings: Sequence[Mapping[str, float]] | None = None,
    ) -> None:
        check_positive_ints(
            "algo.",
            total_frames=total_frames,
            latent_dim=latent_dim,
            meta_batch=meta_batch,
            batch_size=batch_size,
            embedding_batch_size=embedding_batch_size,
            tasks_per_iteration=tasks_per_iteration,
            initial_steps=initial_steps,
            prior_steps=prior_steps,
            train_steps_per_iteration=train_steps_per_iteration,
            eval_every=eval_every,
        )
        if posterior_steps < 0:
            raise ValueError(f"algo.posterior_steps={posterior_steps} must be 0 or more")
        check_positive_floats("algo.", lr=lr, reward_scale=reward_scale, alpha=alpha)  # before any build
        check_fractions("algo.", gamma=gamma, tau=tau)
        check_non_negative("algo.", kl_weight=kl_weight)
        check_evaluation_counts(eval_train_settings, eval_test_settings)
        super().__init__(env_factory, logger, run_dir, seed, progress)
        self.total_frames, self.eval_every = total_frames, eval_every
        self.meta_batch, self.batch_size = meta_batch, batch_size
        self.train_steps_per_iteration = train_steps_per_iteration
        episode_len = env_factory.episode_len
        self.initial_episodes = episodes_for(initial_steps, episode_len)
        self.prior_episodes = episodes_for(prior_steps, episode_len)
        self.posterior_episodes = episodes_for(posterior_steps, episode_len)
        self.counters = PEARLCounters()
        space = self.info.confounder_space
        train_settings = (
            space.settings("train") if train_settings is None else [space.validate(s) for s in train_settings]
        )
        num_settings = len(train_settings)
        pool = initial_pool_steps(num_settings, tasks_per_iteration, self.initial_episodes, episode_len)
        if pool >= total_frames:
            raise ValueError(
                f"algo.total_frames={total_frames} leaves no iteration after PEARL's initial pool of {pool} "
                f"steps ({self.initial_episodes} episode(s) of {episode_len} steps in each of {num_settings} "
                f"training settings, from algo.initial_steps={initial_steps}); raise algo.total_frames or "
                "lower algo.initial_steps"
            )

        obs_dim, act_dim = self.info.obs_dim, self.info.act_dim
        env = self.cached_env("collection", lambda: env_factory.planning_env(tasks_per_iteration))
        inference = make_pearl_inference(transition_dim(obs_dim, act_dim), latent_dim, encoder_hidden_sizes)
        self.actor = make_actor(obs_dim, latent_dim, env.action_spec_unbatched, hidden_sizes, nn.ReLU)
        qvalue = make_pearl_qvalue(obs_dim, act_dim, latent_dim, hidden_sizes)
        self.loss_module = PEARLLoss(
            inference,
            self.actor,
            qvalue,
            kl_weight=kl_weight,
            reward_scale=reward_scale,
            gamma=gamma,
            alpha=alpha,
        )
        self.target_update = SoftUpdate(self.loss_module.sac, tau=tau)
        self.optimizer = torch.optim.Adam(self.loss_module.parameters(), lr=lr)
        generator = self.generator = torch.Generator().manual_seed(seed + 3)
        # every step is stored once: the run's frames and at most one iteration past them
        # the env steps each iteration collects: its settings x (prior + posterior episodes), whole episodes
        episodes = self.prior_episodes + self.posterior_episodes
        self.frames_per_iteration = tasks_per_iteration * episodes * episode_len
        self.replay = SettingReplay(total_frames + self.frames_per_iteration)
        self.collection = PEARLCollection(
            env,
            self.actor,
            inference,
            self.replay,
            space,
            train_settings,
            episode_len,
            embedding_batch_size,
            generator,
        )
        # the settings every evaluation runs, per split ("train", "test")
        self.evaluated_settings = self.settings(eval_train_settings, eval_test_settings)

    @classmethod
    def from_config(cls, cfg: DictConfig, run_dir: Path, resuming: bool) -> PEARLTrainer:
        """PEARL on ``cfg.env`` with ``cfg.algo``'s hyperparameters (no encoder, loss or planner group)."""
        return instantiate(cfg.algo, _convert_="all")(
            instantiate(cfg.env),
            logger_from_config(cfg, run_dir),
            run_dir,
            seed=cfg.seed,
            progress=cfg.progress,
        )

    # -- envs ----------------------------------------------------------------------------------------
    def evaluation_env(self) -> EnvBase:
        """One env per evaluated setting (``evaluated_settings``' train then test), with the online
        posterior, built once: what every evaluation plays."""
        settings = [*self.evaluated_settings["train"], *self.evaluated_settings["test"]]
        return self.cached_env(
            "evaluation",
            lambda: self.with_context(self.env_factory.evaluation_env(settings)),
        )

    def with_context(self, env: EnvBase) -> EnvBase:
        """``env`` with the online posterior on top (what the actor reads), as PPO's ``with_context``."""
        # auto_unwrap: the env factory's envs are TransformedEnvs; the posterior goes after their
        # transforms, in one flat Compose (as PPO's ContextTransform).
        return TransformedEnv(env, PEARLPosterior(self.loss_module.inference.module), auto_unwrap=True)

    # -- state ---------------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            **self.identity(),
            "loss_module": self.loss_module.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "replay": self.replay.state_dict(),
            "counters": self.counters.__dict__,
            "rng": rng_states(self.generator),
        }

    def load_policy(self, state: dict[str, Any]) -> None:
        """Loads a checkpoint's networks (not the optimizer, replay data, counters or RNG states)."""
        self.loss_module.load_state_dict(state["loss_module"])

    def resume(self) -> None:
        """Continues from ``run_dir``'s last checkpoint."""
        state = self.load_own_checkpoint()
        self.load_policy(state)
        self.optimizer.load_state_dict(state["optimizer"])
        self.replay.load_state_dict(state["replay"])
        self.counters = PEARLCounters(**state["counters"])
        restore_rng_states(state["rng"], self.generator)

    # -- the loop ------------------------------------------------------------------------------------
    def train(self) -> list[SettingResult]:
        """Runs the remaining frames; returns the last evaluation's per-setting results."""
        self.log_pending()
        self._reseed_collection()
        bar = tqdm(
            total=self.total_frames, initial=self.counters.frames, desc="PEARL", disable=not self.progress
        )
        try:
            start = time.perf_counter()
            if self.counters.frames == 0:
                pool = self.collection.initial(self.initial_episodes, self.progress)
                self.counters.frames += pool
                bar.update(pool)
            while self.counters.frames < self.total_frames:
                frames = self.collection.iteration(self.prior_episodes, self.posterior_episodes)
                self.counters.frames += frames
                scalars = self.update()
                self.counters.iterations += 1
                bar.update(frames)
                if self.counters.frames >= self.counters.next_eval_frames:
                    self.counters.next_eval_frames = self.counters.frames + self.eval_every
                    start = self._evaluate_and_save(start, scalars)
            if not self.counters.history or self.counters.history[-1]["frames"] != self.counters.frames:
                self._evaluate_and_save(start)
        finally:
            bar.close()
            self.close()
        return [SettingResult(**row) for row in self.counters.history[-1]["results"]]

    def _reseed_collection(self) -> None:
        """Seeds the collection envs from (seed, frames) at a resume point (the run's start and each
        checkpoint), in an uninterrupted run and a resumed one alike, so both collect the same steps
        after it. Every trajectory starts with a reset, so the seed is all the env state there is."""
        self.collection.env.set_seed(self.seed * 100_003 + self.counters.frames)

    def update(self) -> dict[str, float]:
        """``train_steps_per_iteration`` gradient steps; the mean of each logged entry."""
        settings = torch.tensor(self.replay.settings())
        sums: dict[str, float] = {}
        for _ in range(self.train_steps_per_iteration):
            chosen = settings[torch.randint(len(settings), (self.meta_batch,), generator=self.generator)]
            batch = self.collection.context(chosen)
            batch.set("transitions", self.replay.sample(chosen, self.batch_size, self.generator))
            out = self.loss_module(batch)
            loss = sum(value for key, value in out.items() if key.startswith("loss_"))
            if not bool(torch.isfinite(loss)):
                raise NonFiniteLossError(
                    f"the PEARL loss became {float(loss)} after {self.counters.frames} frames; the run "
                    f"stopped and kept its last good checkpoint in {self.run_dir}"
                )
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            self.target_update.step()
            self.counters.updates += 1
            for key, value in out.items():
                sums[key] = sums.get(key, 0.0) + float(value.detach())
        return {f"train/{key}": total / self.train_steps_per_iteration for key, total in sums.items()}

    def _evaluate_and_save(self, start: float, scalars: dict[str, float] | None = None) -> float:
        env = self.evaluation_env()
        results = self.evaluate_policy(
            env, self.actor, self.evaluated_settings["train"], self.evaluated_settings["test"]
        )
        start = self.record_evaluation(results, start, scalars)  # the checkpoint: a resume point
        self._reseed_collection()
        return start
