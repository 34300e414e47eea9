"""Model-free DOMINO: PPO conditioned on a frozen context encoder (Algorithm 2, App. D.2), resumable.

Built on TorchRL's own parts: a ``Collector`` over one vector env of ``env.num_envs`` copies (with
``ContextTransform`` on top when there is an encoder), ``ProbabilisticActor`` (TanhNormal) and
``ValueOperator`` over (observation, context), ``GAE`` and ``IterationKLPENPPOLoss`` (the paper's KL
penalty, adapted once per iteration as in Algorithm 2) or ``ClipPPOLoss``.

Every update: collect ``rollout_len`` steps per env, compute advantages, then ``epochs`` passes of
``minibatches`` minibatches of Adam, drawn without replacement from a ``TensorDictReplayBuffer`` of the
update's frames (as TorchRL's sota PPO does). Every ``eval_every`` frames, at a *resume point*: evaluate
the deterministic policy on the same train and test settings as the model-based recipe (most evaluations
on a few of them: :mod:`~torchrl_domino.training.ppo.evaluation_schedule`), checkpoint, then reseed and
reset the collection envs (see :class:`PPOTrainer`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import Compose, EnvBase, RewardSum, Transform, TransformedEnv
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE
from tqdm import tqdm

from torchrl_domino.modules import (
    ContextEncoder,
    context_shape,
    make_actor,
    make_critic,
    transition_dim,
    update_input_norms,
)
from torchrl_domino.objectives import IterationKLPENPPOLoss
from torchrl_domino.training.envs import DominoEnvFactory, check_evaluation_counts
from torchrl_domino.training.evaluation import SettingResult
from torchrl_domino.training.evaluation_summary import split_means
from torchrl_domino.training.ppo.encoder_sources import frozen_encoder_from_config
from torchrl_domino.training.ppo.evaluation_schedule import (
    EvaluationSchedule,
    check_schedule,
    evaluation_frames,
    updates_to_resume_point,
)
from torchrl_domino.training.ppo.return_scaling import ReturnScaler
from torchrl_domino.training.ppo.update import (
    checked_step,
    collection_scalars,
    explained_variance,
    loss_inputs,
    mark_last_step_truncated,
    minibatch_buffer,
    minibatch_passes,
)
from torchrl_domino.training.run.checkpoint import CheckpointError, restore_rng_states, rng_states
from torchrl_domino.training.run.logger import RunLogger, logger_from_config
from torchrl_domino.training.trainer import Trainer
from torchrl_domino.transforms import ContextTransform
from torchrl_domino.utils.checks import (
    check_fractions,
    check_non_negative,
    check_positive_floats,
    check_positive_ints,
    defaults_of,
)

PPO_LOSSES = ("klpen", "clip")


@dataclass
class PPOCounters:
    """What a PPO run has done so far; saved in every checkpoint."""

    frames: int = 0
    updates: int = 0
    next_eval_frames: int = 0
    seconds: float = 0.0
    history: list[dict[str, Any]] = field(default_factory=list)  # one entry per evaluation
    # wall-clock per phase so far: pretrain (the encoder's, before PPO), collect, update, evaluate
    phase_seconds: dict[str, float] = field(default_factory=dict)

    def add_time(self, phase: str, seconds: float) -> None:
        self.phase_seconds[phase] = self.phase_seconds.get(phase, 0.0) + seconds


def check_ppo_hyperparameters(
    *,
    total_frames: int,
    rollout_len: int,
    epochs: int,
    minibatches: int,
    lr: float,
    gamma: float,
    lmbda: float,
    entropy_coeff: float,
    loss: str,
    max_grad_norm: float | None,
    eval_every: int,
    eval_train_settings: int | None,
    eval_test_settings: int | None,
    interim_eval_train_settings: int | None,
    interim_eval_test_settings: int | None,
    full_eval_every: int,
    full_eval_last: int,
) -> None:
    """Refuses an out-of-range PPO value (:class:`PPOTrainer`'s arguments) with one line naming it."""
    if loss not in PPO_LOSSES:
        raise ValueError(f"algo.loss={loss!r} is not allowed; choose one of {', '.join(PPO_LOSSES)}")
    check_positive_ints(
        "algo.",
        total_frames=total_frames,
        rollout_len=rollout_len,
        epochs=epochs,
        minibatches=minibatches,
        eval_every=eval_every,
    )
    check_positive_floats("algo.", lr=lr)
    check_fractions("algo.", gamma=gamma, lmbda=lmbda)
    check_non_negative("algo.", entropy_coeff=entropy_coeff)
    if max_grad_norm is not None:
        check_positive_floats("algo.", max_grad_norm=max_grad_norm)
    check_evaluation_counts(eval_train_settings, eval_test_settings)
    check_schedule(full_eval_every, full_eval_last, interim_eval_train_settings, interim_eval_test_settings)


class PPOTrainer(Trainer):
    """PPO on π(a | s, c) with a frozen encoder (or none: plain PPO), resumable bit for bit.

    Resume points are the evaluations, every ``eval_every`` frames (and the budget's last update); the
    checkpoint is written there and only there. At each one, in an uninterrupted run as in a resumed one,
    the collection envs are reseeded from (seed, frames) and a fresh ``Collector`` resets every env, so a
    resumed run collects what the uninterrupted one would have. The cost: one truncated episode per
    worker every ``eval_every`` frames (its last step before the resume point is marked truncated, not
    terminated, so GAE bootstraps from V(s')), and a killed run loses the frames since its last resume
    point (at most ``eval_every`` and one rollout).

    Args:
        encoder: the frozen context encoder g_φ, or ``None`` for plain PPO.
        env_factory: builds the collection and evaluation envs.
        logger: where scalars go (``None``: nowhere).
        run_dir: the run directory; checkpoints go to ``run_dir/checkpoints``.
        encoder_info: where the encoder came from (saved with the checkpoint, shown in the table).
        seed: seeds torch, the minibatch sampler and the envs.
        total_frames: env steps of the whole run (paper: 0.5M CartPole/Pendulum, 5M MuJoCo).
        rollout_len: steps per env per update (200).
        epochs, minibatches: passes and minibatches per update (8 × 4).
        lr: Adam's learning rate (5e-4).
        gamma, lmbda: GAE's γ and λ (0.99, 0.95).
        entropy_coeff: the entropy bonus (0.01).
        loss: ``"klpen"`` (KL penalty, Algorithm 2) or ``"clip"``.
        hidden_sizes: of the actor and the critic MLPs.
        max_grad_norm: gradient clipping (``None``: off).
        normalize_inputs: standardise the actor's and the critic's input ``[s, c]`` by running
            statistics, updated after each iteration's update (:class:`~torchrl_domino.modules.
            RunningNormalizer`).
        scale_rewards: divide the rewards the update learns from by the running std of the discounted
            return (:class:`~torchrl_domino.training.ppo.return_scaling.ReturnScaler`); evaluations and the
            logged returns stay raw.
        eval_every: frames between evaluations (paper: 10,000).
        eval_train_settings, eval_test_settings: settings a full evaluation plays (``None``: all).
        interim_eval_train_settings, interim_eval_test_settings: those an interim one plays, spread over
            the full set's (``None``: as many); see :mod:`~torchrl_domino.training.ppo.evaluation_schedule`.
        full_eval_every, full_eval_last: every this-many-th evaluation and the run's last this-many are
            full (``full_eval_every=1``: all, the paper's schedule).
        progress: show tqdm bars.
    """

    kind = "ppo"
    log_step_key = "frames"
    config_groups = ("env", "encoder", "dynamics", "loss", "algo", "pretrain")  # the encoder's pre-training

    def __init__(
        self,
        encoder: ContextEncoder | None,
        env_factory: DominoEnvFactory,
        logger: RunLogger | None,
        run_dir: str | Path,
        encoder_info: dict[str, Any] | None = None,
        *,
        seed: int = 0,
        total_frames: int = 500_000,
        rollout_len: int = 200,
        epochs: int = 8,
        minibatches: int = 4,
        lr: float = 5e-4,
        gamma: float = 0.99,
        lmbda: float = 0.95,
        entropy_coeff: float = 0.01,
        loss: str = "klpen",
        hidden_sizes: tuple[int, ...] = (64, 64),
        max_grad_norm: float | None = 0.5,
        normalize_inputs: bool = True,
        scale_rewards: bool = True,
        eval_every: int = 10_000,
        eval_train_settings: int | None = 8,
        eval_test_settings: int | None = None,
        interim_eval_train_settings: int | None = 2,
        interim_eval_test_settings: int | None = 4,
        full_eval_every: int = 10,
        full_eval_last: int = 5,
        progress: bool = True,
    ) -> None:
        check_ppo_hyperparameters(
            total_frames=total_frames, rollout_len=rollout_len, epochs=epochs, minibatches=minibatches,
            lr=lr, gamma=gamma, lmbda=lmbda, entropy_coeff=entropy_coeff, loss=loss,
            max_grad_norm=max_grad_norm, eval_every=eval_every, eval_train_settings=eval_train_settings,
            eval_test_settings=eval_test_settings, interim_eval_train_settings=interim_eval_train_settings,
            interim_eval_test_settings=interim_eval_test_settings, full_eval_every=full_eval_every,
            full_eval_last=full_eval_last,
        )  # fmt: skip
        super().__init__(env_factory, logger, run_dir, seed, progress)
        self.encoder = encoder
        self.encoder_info = encoder_info or {"source": "none"}
        self.frames_per_batch = rollout_len * env_factory.num_envs
        if total_frames < self.frames_per_batch:
            raise ValueError(
                f"algo.total_frames={total_frames} is less than one rollout: rollout_len × env.num_envs "
                f"= {rollout_len} × {env_factory.num_envs} = {self.frames_per_batch}"
            )
        self.total_frames = total_frames
        self.epochs = epochs
        self.max_grad_norm = max_grad_norm
        self.eval_every = eval_every
        self.counters = PPOCounters()
        self.counters.add_time("pretrain", self.encoder_info.get("seconds", 0.0))

        context_size = 0
        if encoder is not None:
            dims = transition_dim(self.info.obs_dim, self.info.act_dim)
            num_contexts, context_dim = context_shape(encoder, env_factory.history_len, dims)
            context_size = num_contexts * context_dim
        action_spec = self.collection_env().action_spec_unbatched
        obs_dim = self.info.obs_dim
        self.actor = make_actor(
            obs_dim, context_size, action_spec, hidden_sizes, normalize_inputs=normalize_inputs
        )
        self.critic = make_critic(obs_dim, context_size, hidden_sizes, normalize_inputs=normalize_inputs)
        self.return_scaler = ReturnScaler(gamma) if scale_rewards else None
        loss_class = IterationKLPENPPOLoss if loss == "klpen" else ClipPPOLoss
        # the explained variance is logged once an update from GAE's targets (update), not per minibatch
        self.loss_module = loss_class(
            self.actor, self.critic, entropy_coeff=entropy_coeff, log_explained_variance=False
        )
        self.advantage = GAE(gamma=gamma, lmbda=lmbda, value_network=self.critic, average_gae=True)
        self.optimizer = torch.optim.Adam(self.loss_module.parameters(), lr=lr)
        self.minibatch_generator = torch.Generator().manual_seed(seed + 3)
        self.minibatch_buffer = minibatch_buffer(self.frames_per_batch, minibatches, self.minibatch_generator)
        # the settings a full evaluation runs, per split ("train", "test"), and those an interim one runs
        self.evaluated_settings = self.settings(eval_train_settings, eval_test_settings)
        self.evaluation_schedule = EvaluationSchedule.build(
            self.evaluated_settings,
            len(evaluation_frames(total_frames, self.frames_per_batch, eval_every)),
            full_eval_every,
            full_eval_last,
            interim_eval_train_settings,
            interim_eval_test_settings,
        )
        self.interim_settings = self.evaluation_schedule.interim(self.evaluated_settings)

    @classmethod
    def from_config(cls, cfg: DictConfig, run_dir: Path, resuming: bool) -> PPOTrainer:
        """Algorithm 2: a frozen encoder (from a run, pre-trained here, or none) and PPO over the env."""
        build = instantiate(cfg.algo, _convert_="all")
        # the algo's values before the encoder's pre-training, which can take minutes
        check_ppo_hyperparameters(**defaults_of(cls.__init__, check_ppo_hyperparameters, build.keywords))
        env_factory = instantiate(cfg.env)
        encoder, encoder_info = frozen_encoder_from_config(cfg, env_factory, resuming)
        return build(
            encoder,
            env_factory,
            logger_from_config(cfg, run_dir),
            run_dir,
            encoder_info,
            seed=cfg.seed,
            progress=cfg.progress,
        )

    # -- envs ----------------------------------------------------------------------------------------
    def _with_context(self, env: EnvBase, *extra: Transform) -> EnvBase:
        transforms = [ContextTransform(self.encoder)] if self.encoder is not None else []
        transforms += extra
        # auto_unwrap: a plain (one-worker) env is itself a TransformedEnv; its transforms and ours
        # become one Compose.
        return TransformedEnv(env, Compose(*transforms), auto_unwrap=True) if transforms else env

    def with_context(self, env: EnvBase) -> EnvBase:
        """``env`` with the frozen encoder's ``ContextTransform`` on top (what the actor reads), or
        ``env`` itself for plain PPO: how ``python -m torchrl_domino.analysis.analyze`` runs the policy."""
        return self._with_context(env)

    def load_policy(self, state: dict[str, Any]) -> None:
        """Loads a checkpoint's encoder, actor-critic and reward scaler, whose std is the unit of the
        critic's values (not the optimizer, counters or RNG states)."""
        if self.encoder is not None and state["encoder"] is not None:
            self.encoder.load_state_dict(state["encoder"])
        self.loss_module.load_state_dict(state["loss_module"])
        if self.return_scaler is not None and state.get("return_scaler") is not None:
            self.return_scaler.load_state_dict(state["return_scaler"])

    def collection_env(self) -> EnvBase:
        """The training envs with the context and the episode-return sum, built once: what the
        ``Collector`` steps."""
        return self.cached_env(
            "collection", lambda: self._with_context(self.env_factory.collection_env("train"), RewardSum())
        )

    def evaluation_env(self, full: bool = True) -> EnvBase:
        """One env per evaluated setting (``evaluated_settings``' train then test; ``full=False``: the
        ``interim_settings``), with the context, built once: what every full (interim) evaluation plays."""
        chosen = self.evaluated_settings if full else self.interim_settings
        settings = [*chosen["train"], *chosen["test"]]
        return self.cached_env(
            "evaluation" if full else "evaluation/interim",
            lambda: self._with_context(self.env_factory.evaluation_env(settings)),
        )

    # -- state ---------------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            **self.identity(),
            "encoder_info": self.encoder_info,
            "encoder": self.encoder.state_dict() if self.encoder is not None else None,
            "loss_module": self.loss_module.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "return_scaler": self.return_scaler.state_dict() if self.return_scaler is not None else None,
            "counters": self.counters.__dict__,
            "rng": rng_states(self.minibatch_generator),
        }

    def resume(self) -> None:
        """Continues from ``run_dir``'s last checkpoint."""
        state = self.load_own_checkpoint()
        if "return_scaler" not in state:
            raise CheckpointError(
                f"the checkpoint in {self.run_dir} was made before algo.normalize_inputs and "
                "algo.scale_rewards existed, which this code turns on; rerun it from "
                "the start, or resume it with the commit that made it"
            )
        self.load_policy(state)
        self.optimizer.load_state_dict(state["optimizer"])
        self.counters = PPOCounters(**state["counters"])
        restore_rng_states(state["rng"], self.minibatch_generator)

    # -- the loop ------------------------------------------------------------------------------------
    def train(self) -> list[SettingResult]:
        """Runs the remaining frames, one stretch to the next resume point at a time; returns the last
        evaluation's per-setting results."""
        self.log_pending()
        env = self.collection_env()
        bar = tqdm(
            total=self.total_frames, initial=self.counters.frames, desc="PPO", disable=not self.progress
        )
        try:
            while self.total_frames - self.counters.frames >= self.frames_per_batch:
                self._run_to_resume_point(env, bar)
        finally:
            bar.close()
            self.close()
        return [SettingResult(**row) for row in self.counters.history[-1]["results"]]

    def _updates_to_resume_point(self) -> int:
        """Updates until the next resume point: the first to reach ``next_eval_frames``, or the budget's
        last."""
        counters = self.counters
        return updates_to_resume_point(
            counters.frames, counters.next_eval_frames, self.total_frames, self.frames_per_batch
        )

    def collector(self, env: EnvBase, batches: int) -> Collector:
        """A ``Collector`` of ``batches`` batches of ``rollout_len`` steps per env from ``env`` with the
        stochastic actor; it resets every env first."""
        return Collector(
            env,
            self.actor,
            frames_per_batch=self.frames_per_batch,
            total_frames=batches * self.frames_per_batch,
            auto_register_policy_transforms=False,
        )

    def _run_to_resume_point(self, env: EnvBase, bar: tqdm) -> None:
        start = time.perf_counter()
        updates = self._updates_to_resume_point()
        env.set_seed(self.seed * 100_003 + self.counters.frames)
        if self.return_scaler is not None:
            self.return_scaler.reset()  # the new Collector's reset starts every episode anew
        # a new Collector resets every env and numbers trajectories from 0, as the resumed run's does
        collector = self.collector(env, updates)
        clock = time.perf_counter()
        for update, batch in enumerate(collector):
            collected = time.perf_counter()
            self.counters.add_time("collect", collected - clock)
            scalars = collection_scalars(batch)
            if update == updates - 1:  # the envs reset after this batch: its episodes are cut here
                mark_last_step_truncated(batch)
            scalars = {**self.update(batch), **scalars}
            self.counters.frames += batch.numel()
            self.counters.updates += 1
            bar.update(batch.numel())
            clock = time.perf_counter()
            self.counters.add_time("update", clock - collected)
        collector.shutdown(close_env=False)
        self.counters.next_eval_frames = self.counters.frames + self.eval_every
        self._evaluate_and_save(start, scalars)

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """Reward scaling and GAE, then ``epochs`` × ``minibatches`` Adam steps on the PPO loss, then the
        input normalisers' update; the mean losses, the critic's explained variance and the reward scale."""
        if self.return_scaler is not None:
            reward = self.return_scaler(batch["next", "reward"], batch["next", "done"])
            batch.set(("next", "reward"), reward)
        with torch.no_grad():
            self.advantage(batch)
        diagnostics = {"train/explained_variance": explained_variance(batch)}
        if self.return_scaler is not None:
            diagnostics["train/reward_scale"] = self.return_scaler.scale
        flat = batch.reshape(-1)
        sums: dict[str, float] = {}
        steps = 0
        where = f"after {self.counters.frames} frames; the run stopped and kept its last good checkpoint"
        inputs = loss_inputs(self.loss_module, flat)
        for minibatch in minibatch_passes(self.minibatch_buffer, inputs, self.epochs):
            out = self.loss_module(minibatch)
            terms = [value for key, value in out.items() if key.startswith("loss_")]
            loss = terms[0] if len(terms) == 1 else sum(terms[1:], terms[0])
            checked_step(self.optimizer, loss, self.max_grad_norm, f"{where} in {self.run_dir}")
            steps += 1
            for key, value in out.items():
                if key.startswith("loss_") or key in ("kl", "entropy"):
                    value = value.detach()
                    sums[key] = sums.get(key, 0.0) + float(value if value.ndim == 0 else value.mean())
        scalars = {f"train/{key}": total / steps for key, total in sums.items()} | diagnostics
        if isinstance(self.loss_module, IterationKLPENPPOLoss):
            # Algorithm 2: λ follows KL[π_old | π_θ] of the whole iteration, measured after its updates
            with torch.no_grad():
                kl = float(self.loss_module(flat)["kl"].mean())
            scalars["train/kl_iteration"] = kl
            scalars["train/kl_coeff"] = self.loss_module.adapt_beta(kl)
        # after the update, so that each iteration collects and learns under the same statistics
        for network in (self.actor, self.critic):  # the loss module holds these same tensors
            update_input_norms(network, flat)
        return scalars

    def _evaluate_and_save(self, start: float, scalars: dict[str, float]) -> None:
        """The deterministic actor on every evaluated setting (a full evaluation) or on the interim
        settings, then the checkpoint and the log."""
        full = self.evaluation_schedule.is_full(len(self.counters.history))
        settings = self.evaluated_settings if full else self.interim_settings
        clock = time.perf_counter()
        results = self.evaluate_policy(
            self.evaluation_env(full), self.actor, settings["train"], settings["test"]
        )
        self.counters.add_time("evaluate", time.perf_counter() - clock)
        tracked = self.evaluation_schedule.tracked(results) if full else results
        tracked_returns = {
            f"eval/{split}/tracked_return": means["episode_return"]
            for split, means in split_means(tracked).items()
        }
        phases = {f"time/{phase}": seconds for phase, seconds in self.counters.phase_seconds.items()}
        self.record_evaluation(
            results, start, {**scalars, **phases, **tracked_returns, "eval/full": float(full)}
        )
