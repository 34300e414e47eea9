"""Model-based DOMINO: Algorithm 1 of the paper, on TorchRL collectors, resumable.

Each iteration (paper App. B, Alg. 1; App. D.1):

1. **collect** ``trajectories_per_iteration`` episodes of ``episode_len`` steps under random train
   settings, through the run's one TorchRL ``Collector`` over one env per trajectory (batched, so the
   CEM planner plans every trajectory of the iteration in one call): random actions in iteration 0,
   the planner afterwards (:class:`~torchrl_domino.training.collection.IterationCollector`);
2. **store** them in a ``TensorDictReplayBuffer`` (``setting_id``, ``confounders`` and a
   ``TrajCounter``'s run-wide ids as ``("collector", "traj_ids")`` kept; histories are rebuilt
   from the stored steps when sampling);
3. **train** the encoder and the dynamics for ``epochs`` passes over the buffer, in Algorithm 1's order:
   an encoder step on L_NCE (RIA: its relation loss), then a step of encoder and dynamics on L_pred;
4. **evaluate** the planner on a spread of train settings and on every test setting: return, one-step
   and multi-step prediction error (iterations before the last may evaluate fewer settings, for
   speed: ``interim_eval_train_settings``/``interim_eval_test_settings``);
5. **checkpoint** everything (see :mod:`~torchrl_domino.training.run.checkpoint`), then log.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_domino.data import ContextBatchSampler
from torchrl_domino.objectives import ContextModel
from torchrl_domino.objectives.from_config import build_context_model_from_config
from torchrl_domino.planners import ContextCEMPlanner
from torchrl_domino.training.collection import IterationCollector, collection_scalars
from torchrl_domino.training.context_updater import ContextModelUpdater, NonFiniteLossError
from torchrl_domino.training.envs import DominoEnvFactory, require_reward_fn
from torchrl_domino.training.evaluation import SettingResult
from torchrl_domino.training.evaluation_summary import summarize
from torchrl_domino.training.model_based.budget import (
    check_model_based_budget,
    evaluation_episode_len,
    evaluation_plan,
)
from torchrl_domino.training.model_based.steps import build_planner, evaluate_planner, train_steps
from torchrl_domino.training.normalizers import fit_normalizers
from torchrl_domino.training.ppo.encoder_sources import encoder_source
from torchrl_domino.training.run.checkpoint import restore_rng_states, rng_states
from torchrl_domino.training.run.logger import RunLogger, logger_from_config
from torchrl_domino.training.trainer import Trainer
from torchrl_domino.utils.checks import check_positive_floats


@dataclass
class RunCounters:
    """What a run has done so far; saved in every checkpoint."""

    iteration: int = 0  # completed iterations
    frames: int = 0  # env steps collected
    gradient_steps: int = 0
    next_traj_id: int = 0  # the collection TrajCounter's count: the id of the next episode
    seconds: float = 0.0  # wall-clock time spent, summed over resumed segments
    history: list[dict[str, Any]] = field(default_factory=list)  # per-iteration scalars


class ModelBasedTrainer(Trainer):
    """Runs Algorithm 1 for ``iterations`` iterations; every argument after ``*`` is a recipe value.

    Args:
        context_model: encoder, trajectory encoder, dynamics and loss of one preset.
        planner_factory: ``planner_factory(dynamics, reward_fn, action_low, action_high,
            context_encoder=, done_fn=, generator=)`` → the CEM policy (a Hydra partial).
        env_factory: builds the collection and evaluation envs.
        logger: where scalars go (``None``: nowhere).
        run_dir: the run directory; checkpoints go to ``run_dir/checkpoints``.
        seed: seeds torch, the planner's and the sampler's generators, and every env (per iteration).
        iterations, trajectories_per_iteration: P and the trajectories collected per iteration (10, 10).
        epochs: passes over the buffer per iteration (50); a pass is ``ceil(len(buffer) / batch_size)``
            gradient steps.
        batch_size, lr: Adam on both the encoders and the dynamics (128, 1e-4).
        compute_dtype: the update's autocast dtype (``"bfloat16"``: about twice the speed on CPUs
            with bf16 matmuls, float32 parameters and losses; ``None``: float32). See
            :class:`~torchrl_domino.training.ContextModelUpdater`.
        dynamics_weight_decays, encoder_weight_decays: per-layer L2 on the dynamics' and the context
            encoder's weights (empty: none, the appendix's text; ``budget=official``: the official
            code's, :class:`~torchrl_domino.training.ContextModelUpdater`).
        num_negatives, future_len: K − 1 (15) and H_future (5) of the batches.
        episodes_per_setting: consecutive episodes of each drawn setting in an iteration's collection,
            drawn without replacement (:func:`~torchrl_domino.transforms.draw_schedule`): an iteration
            holds ``trajectories_per_iteration / episodes_per_setting`` distinct settings (1: the
            paper's one episode per setting; 2, the recipes' default: each drawn setting gives
            I(c; T) positives from another episode from the first iteration on).
        min_history: the fewest history transitions of a training anchor: 0 trains the encoder on
            episode starts too, which the planner acts on; ``history_len`` is the paper's rule.
        eval_train_settings, eval_test_settings: how many train / test settings to evaluate (spread
            evenly; ``None``: all).
        interim_eval_train_settings, interim_eval_test_settings: the same, for the iterations before
            the last (``None``: as many as the last). Evaluation plans every setting's episode, so
            on the paper's budget evaluating all 24 settings every iteration costs more than
            collecting; the last iteration always evaluates the full set.
        prediction_horizon: steps of the multi-step prediction error (H_future).
        eval_episode_len: steps of each evaluation episode (``None``: ``episode_len``, as collected).
            Shorter than the collected episodes, it keeps returns comparable across budgets that
            collect episodes of other lengths (the first ``eval_episode_len`` steps of the same episode).
        collect_chunk: steps per env and collector batch (the progress bar's granularity); it divides
            ``episode_len`` (or is at least as long: one batch per episode).
        progress: show tqdm bars.
    """

    kind = "model_based"

    def __init__(
        self,
        context_model: ContextModel,
        planner_factory: Callable[..., ContextCEMPlanner],
        env_factory: DominoEnvFactory,
        logger: RunLogger | None,
        run_dir: str | Path,
        *,
        seed: int = 0,
        iterations: int = 10,
        trajectories_per_iteration: int = 10,
        epochs: int = 50,
        batch_size: int = 128,
        lr: float = 1e-4,
        compute_dtype: str | None = None,
        dynamics_weight_decays: tuple[float, ...] | list[float] = (),
        encoder_weight_decays: tuple[float, ...] | list[float] = (),
        num_negatives: int = 15,
        future_len: int = 5,
        episodes_per_setting: int = 1,
        min_history: int = 0,
        eval_train_settings: int | None = 8,
        eval_test_settings: int | None = None,
        interim_eval_train_settings: int | None = None,
        interim_eval_test_settings: int | None = None,
        prediction_horizon: int = 5,
        eval_episode_len: int | None = None,
        collect_chunk: int = 50,
        progress: bool = True,
    ) -> None:
        check_positive_floats("algo.", lr=lr)  # before any env or network is built
        super().__init__(env_factory, logger, run_dir, seed, progress)
        info = self.info
        require_reward_fn(info)  # the planner scores imagined transitions with the env's exact reward
        contrastive = context_model.loss.reads_episode_pairs  # only InfoNCE and RIA read the pairs
        check_model_based_budget(
            env_factory,
            iterations,
            trajectories_per_iteration,
            epochs,
            future_len,
            episodes_per_setting,
            collect_chunk,
            contrastive,
            prediction_horizon,
        )
        self._eval_settings = evaluation_plan(
            self.settings,
            eval_train_settings,
            eval_test_settings,
            interim_eval_train_settings,
            interim_eval_test_settings,
        )
        self.model, self.iterations, self.epochs = context_model, iterations, epochs
        self.batch_size, self.future_len = batch_size, future_len
        self.trajectories_per_iteration = trajectories_per_iteration
        self.episodes_per_setting, self.prediction_horizon = episodes_per_setting, prediction_horizon
        self.collect_chunk = min(collect_chunk, env_factory.episode_len)
        self.eval_episode_len = evaluation_episode_len(eval_episode_len, env_factory.episode_len)
        self.counters = RunCounters()

        self.planner_generator = torch.Generator().manual_seed(seed + 1)
        self.sampler_generator = torch.Generator().manual_seed(seed + 2)
        self.planner = build_planner(planner_factory, context_model, info, self.planner_generator)
        self.frames_per_iteration = trajectories_per_iteration * env_factory.episode_len
        self.buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(iterations * self.frames_per_iteration)
        )
        self.sampler = ContextBatchSampler(
            self.buffer,
            history_len=env_factory.history_len,
            future_len=future_len,
            num_negatives=num_negatives,
            batch_size=batch_size,
            drop_short_trajectories=True,  # early terminations and the cut at a batch's end
            generator=self.sampler_generator,
            min_history=min_history,
            **context_model.loss.sampler_options,
        )
        self.updater = ContextModelUpdater(
            context_model, lr, compute_dtype, dynamics_weight_decays, encoder_weight_decays
        )
        self._collection: IterationCollector | None = None  # built at the first collection

    @classmethod
    def from_config(cls, cfg: DictConfig, run_dir: Path, resuming: bool) -> ModelBasedTrainer:
        """Algorithm 1: the loss preset's model, the planner and the env of ``cfg``."""
        if encoder_source(cfg) != "pretrain":
            raise ValueError(
                f"encoder source {encoder_source(cfg)!r} works with algo=ppo only; use encoder=mlp"
            )
        env_factory = instantiate(cfg.env)
        model = build_context_model_from_config(cfg, env_factory.info())
        return instantiate(cfg.algo, _convert_="all")(
            model,
            instantiate(cfg.planner),
            env_factory,
            logger_from_config(cfg, run_dir),
            run_dir,
            seed=cfg.seed,
            progress=cfg.progress,
        )

    # -- state ---------------------------------------------------------------------------------------
    def _modules(self) -> dict[str, torch.nn.Module]:
        loss = self.model.loss
        parts = {
            "context_encoder": self.model.context_encoder,
            "trajectory_encoder": self.model.trajectory_encoder,
            "dynamics": self.model.dynamics,
            # the losses' own trained parts (CLUB's critic, RIA's head): a resumed run needs them too
            "cross_critic": getattr(loss.infonce_loss, "cross_critic", None),
            "relational_head": getattr(loss.relation_loss, "relational_head", None),
        }
        return {name: module for name, module in parts.items() if module is not None}

    def state_dict(self) -> dict[str, Any]:
        return {
            **self.identity(),
            "modules": {name: m.state_dict() for name, m in self._modules().items()},
            "optimizers": self.updater.state_dict(),
            "buffer": self.buffer[: len(self.buffer)] if len(self.buffer) else None,
            "counters": self.counters.__dict__,
            "rng": rng_states(self.planner_generator, self.sampler_generator),
        }

    def load_modules(self, modules: dict[str, dict[str, Any]]) -> None:
        """Loads a checkpoint's ``"modules"`` only: what ``python -m torchrl_domino.analysis.analyze``
        needs."""
        for name, module in self._modules().items():
            module.load_state_dict(modules[name])

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.load_modules(state["modules"])
        self.updater.load_state_dict(state["optimizers"])
        if state["buffer"] is not None:
            self.buffer.extend(state["buffer"])
        self.counters = RunCounters(**state["counters"])
        restore_rng_states(state["rng"], self.planner_generator, self.sampler_generator)

    def identity(self) -> dict[str, Any]:
        return {**super().identity(), "preset": self.model.preset.name}

    def resume(self) -> None:
        """Continues from ``run_dir``'s last checkpoint."""
        self.load_state_dict(self.load_own_checkpoint())

    def summary(self) -> dict[str, Any]:
        return {**super().summary(), "buffer_size": len(self.buffer)}

    def compute_dtypes(self) -> dict[str, str]:
        parts = {
            "planner": getattr(self.planner, "compute_choice", None),
            "update": self.updater.compute_choice,
        }
        return {name: choice.reason for name, choice in parts.items() if choice is not None}

    # -- the loop ------------------------------------------------------------------------------------
    def train(self) -> list[SettingResult]:
        """Runs the remaining iterations; returns the last evaluation's per-setting results."""
        self.log_pending()
        try:
            while self.counters.iteration < self.iterations:
                start = time.perf_counter()
                scalars, results = self._iteration(self.counters.iteration)
                self.counters.seconds += time.perf_counter() - start
                scalars["time/seconds"] = self.counters.seconds
                self.counters.history.append({"scalars": scalars, "results": [r.as_dict() for r in results]})
                self.counters.iteration += 1
                self.checkpoint_and_log()
        finally:
            self.close()
        last = self.counters.history[-1]["results"] if self.counters.history else []
        return [SettingResult(**row) for row in last]

    def _iteration(self, iteration: int) -> tuple[dict[str, float], list[SettingResult]]:
        """Collect, train, evaluate; the scalars include each phase's wall-clock (``time/<phase>``)."""
        clock = time.perf_counter()
        scalars = self._collect(iteration)
        scalars["time/collect"], clock = time.perf_counter() - clock, time.perf_counter()
        fit_normalizers(self.model, self.buffer[: len(self.buffer)], self.env_factory.history_len)
        scalars.update(self._train_epochs(iteration))
        scalars["time/train"], clock = time.perf_counter() - clock, time.perf_counter()
        results = self._evaluate(iteration)
        scalars["time/evaluate"] = time.perf_counter() - clock
        scalars.update(summarize(results))
        return scalars, results

    def _collect(self, iteration: int) -> dict[str, float]:
        collection = self._collection_built()
        self.planner.reset_plans()
        data = collection.collect(
            self._env_seed(iteration),
            description=f"iter {iteration}: collecting ({'random' if iteration == 0 else 'planner'})",
            progress=self.progress,
        )
        self.counters.next_traj_id = collection.traj_count
        self.buffer.extend(data)
        self.counters.frames += data.numel()
        return {"collect/frames": float(self.counters.frames), **collection_scalars(data)}

    def _train_epochs(self, iteration: int) -> dict[str, float]:
        steps = self.epochs * math.ceil(len(self.buffer) / self.batch_size)
        try:
            scalars = train_steps(self.sampler, self.updater, steps, f"iteration {iteration}", self.progress)
        except NonFiniteLossError as error:
            raise NonFiniteLossError(
                f"{error}; the run stopped and kept its last good checkpoint "
                f"({self.counters.iteration} iterations) in {self.run_dir}"
            ) from None
        self.counters.gradient_steps += steps
        scalars["train/gradient_steps"] = float(self.counters.gradient_steps)
        return scalars

    def _evaluate(self, iteration: int) -> list[SettingResult]:
        which = "final" if iteration == self.iterations - 1 else "interim"
        settings = self._eval_settings[which]
        return evaluate_planner(
            self.cached_env(
                f"evaluation/{which}",
                lambda: self.env_factory.evaluation_env(settings["train"] + settings["test"]),
            ),
            self.planner,
            self.model,
            settings,
            self.info.confounder_space.names,
            self.eval_episode_len,
            self.prediction_horizon,
            seed=self.seed + 1_000_003,
            progress=self.progress,
            description=f"iter {iteration}: evaluating",
        )

    def _env_seed(self, iteration: int) -> int:
        # A seed per (run seed, iteration): a resumed run's envs draw what the uninterrupted run drew.
        return self.seed * 100_003 + iteration * 7919

    def _collection_built(self) -> IterationCollector:
        if self._collection is None:
            self._collection = IterationCollector(
                self.env_factory.planning_env(self.trajectories_per_iteration, "train"),
                self.planner,
                self.info.confounder_space,
                self.episodes_per_setting,
                self.env_factory.episode_len,
                self.collect_chunk,
                random_frames=max(self.frames_per_iteration - self.counters.frames, 0),  # 0 once resumed
                traj_count=self.counters.next_traj_id,
            )
        return self._collection

    def close(self) -> None:
        if self._collection is not None:
            self._collection.close()
            self._collection = None
        super().close()
