"""Model-based DOMINO: Algorithm 1 of the paper, on TorchRL collectors, resumable.

Each iteration (paper App. B, Alg. 1; App. D.1):

1. **collect** ``trajectories_per_iteration`` episodes of ``episode_len`` steps under random train
   settings, through a TorchRL ``Collector`` over the batched env: random actions in iteration 0, the
   CEM planner afterwards;
2. **store** them in a ``TensorDictReplayBuffer`` (``setting_id``, ``confounders`` and globally unique
   ``("collector", "traj_ids")`` kept; histories are rebuilt from the stored steps when sampling);
3. **train** the encoder and the dynamics for ``epochs`` passes over the buffer, in Algorithm 1's order:
   an encoder step on L_NCE, then a step of encoder and dynamics on L_pred;
4. **evaluate** the planner on a spread of train settings and on every test setting: return, one-step
   and multi-step prediction error;
5. **checkpoint** everything (see :mod:`~torchrl_domino.training.checkpoint`), then log.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.envs.utils import RandomPolicy
from tqdm import tqdm

from torchrl_domino import keys
from torchrl_domino.data import ContextBatchSampler
from torchrl_domino.objectives import ContextModel
from torchrl_domino.planners import CEMPlanner
from torchrl_domino.probing import fit_normalizers
from torchrl_domino.training.checkpoint import (
    CHECKPOINT_DIR,
    load_checkpoint,
    restore_rng_states,
    rng_states,
    save_checkpoint,
)
from torchrl_domino.training.envs import DominoEnvFactory, evaluation_settings
from torchrl_domino.training.evaluation import SettingResult, evaluate_settings
from torchrl_domino.training.report import summarize
from torchrl_domino.training.run_logger import RunLogger

# Keys the env writes for the policy that the buffer does not need: the sampler rebuilds histories
# from the stored steps, so storing them would only multiply memory by H.
_NOT_STORED = (keys.HISTORY, keys.HISTORY_MASK, ("next", keys.HISTORY), ("next", keys.HISTORY_MASK))


class NonFiniteLossError(RuntimeError):
    """A loss became NaN or inf; the run stops and keeps its last good checkpoint."""


@dataclass
class RunCounters:
    """What a run has done so far; saved in every checkpoint."""

    iteration: int = 0  # completed iterations
    frames: int = 0  # env steps collected
    gradient_steps: int = 0
    next_traj_id: int = 0  # stored trajectory ids are unique across iterations
    seconds: float = 0.0  # wall-clock time spent, summed over resumed segments
    history: list[dict[str, Any]] = field(default_factory=list)  # per-iteration scalars


def _check_budget(
    env_factory: DominoEnvFactory,
    iterations: int,
    trajectories_per_iteration: int,
    epochs: int,
    future_len: int,
) -> None:
    """One-line errors for budgets the loop cannot run, before any env or model work starts."""
    for name, value in (
        ("iterations", iterations),
        ("trajectories_per_iteration", trajectories_per_iteration),
        ("epochs", epochs),
        ("future_len", future_len),
    ):
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"algo.{name}={value!r} must be a positive int")
    window = env_factory.history_len + future_len
    if env_factory.episode_len < window:
        raise ValueError(
            f"env.episode_len={env_factory.episode_len} is too short for one training window: it must be "
            f">= history_len + future_len = {env_factory.history_len} + {future_len} = {window}"
        )
    if trajectories_per_iteration < 2:
        raise ValueError(
            f"algo.trajectories_per_iteration={trajectories_per_iteration} must be >= 2: InfoNCE needs "
            "trajectories of at least two settings"
        )
    if trajectories_per_iteration % env_factory.num_workers:
        raise ValueError(
            f"algo.trajectories_per_iteration={trajectories_per_iteration} must be a multiple of "
            f"env.num_workers={env_factory.num_workers} (each worker collects whole episodes)"
        )


class ModelBasedTrainer:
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
        num_negatives, future_len: K − 1 (15) and H_future (5) of the batches.
        eval_train_settings: how many train settings to evaluate (spread evenly; ``None``: all).
        eval_test_settings: how many test settings to evaluate (``None``: all).
        prediction_horizon: steps of the multi-step prediction error (H_future).
        collect_chunk: steps per env and collector batch (the progress bar's granularity).
        progress: show tqdm bars.
    """

    def __init__(
        self,
        context_model: ContextModel,
        planner_factory: Callable[..., CEMPlanner],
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
        num_negatives: int = 15,
        future_len: int = 5,
        eval_train_settings: int | None = 8,
        eval_test_settings: int | None = None,
        prediction_horizon: int = 5,
        collect_chunk: int = 50,
        progress: bool = True,
    ) -> None:
        _check_budget(env_factory, iterations, trajectories_per_iteration, epochs, future_len)
        self.model = context_model
        self.env_factory = env_factory
        self.logger = logger
        self.run_dir = Path(run_dir)
        self.seed = seed
        self.iterations = iterations
        self.trajectories_per_iteration = trajectories_per_iteration
        self.epochs = epochs
        self.batch_size = batch_size
        self.future_len = future_len
        self.prediction_horizon = prediction_horizon
        self.collect_chunk = min(collect_chunk, env_factory.episode_len)
        self.progress = progress
        self.counters = RunCounters()

        info = env_factory.info()
        self.info = info
        self.planner_generator = torch.Generator().manual_seed(seed + 1)
        self.sampler_generator = torch.Generator().manual_seed(seed + 2)
        self.planner = planner_factory(
            context_model.dynamics,
            info.reward_fn,
            torch.tensor(info.action_low),
            torch.tensor(info.action_high),
            context_encoder=context_model.context_encoder,
            done_fn=info.done_fn,
            generator=self.planner_generator,
        )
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
        )
        encoder_params = [
            p
            for module in (context_model.context_encoder, context_model.trajectory_encoder)
            if module is not None
            for p in module.parameters()
        ]
        self.encoder_optimizer = torch.optim.Adam(encoder_params, lr=lr) if encoder_params else None
        self.dynamics_optimizer = torch.optim.Adam(context_model.dynamics.parameters(), lr=lr)
        self._train_settings = evaluation_settings(info.confounder_space, "train", eval_train_settings)
        self._test_settings = evaluation_settings(info.confounder_space, "test", eval_test_settings)
        self._collection_env: EnvBase | None = None
        self._evaluation_env: EnvBase | None = None

    # -- state ---------------------------------------------------------------------------------------
    def _modules(self) -> dict[str, torch.nn.Module]:
        parts = {
            "context_encoder": self.model.context_encoder,
            "trajectory_encoder": self.model.trajectory_encoder,
            "dynamics": self.model.dynamics,
        }
        return {name: module for name, module in parts.items() if module is not None}

    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        parts = {"encoder": self.encoder_optimizer, "dynamics": self.dynamics_optimizer}
        return {name: opt for name, opt in parts.items() if opt is not None}

    def state_dict(self) -> dict[str, Any]:
        return {
            "kind": "model_based",
            "env_id": self.info.env_id,
            "preset": self.model.preset.name,
            "modules": {name: m.state_dict() for name, m in self._modules().items()},
            "optimizers": {name: o.state_dict() for name, o in self._optimizers().items()},
            "buffer": self.buffer[: len(self.buffer)] if len(self.buffer) else None,
            "counters": self.counters.__dict__,
            "rng": rng_states(self.planner_generator, self.sampler_generator),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name, module in self._modules().items():
            module.load_state_dict(state["modules"][name])
        for name, optimizer in self._optimizers().items():
            optimizer.load_state_dict(state["optimizers"][name])
        if state["buffer"] is not None:
            self.buffer.extend(state["buffer"])
        self.counters = RunCounters(**state["counters"])
        restore_rng_states(state["rng"], self.planner_generator, self.sampler_generator)

    def resume(self) -> None:
        """Continues from ``run_dir``'s last checkpoint."""
        state = load_checkpoint(self.run_dir)
        expected = {"kind": "model_based", "env_id": self.info.env_id, "preset": self.model.preset.name}
        found = {k: state.get(k) for k in expected}
        if found != expected:
            raise ValueError(f"checkpoint in {self.run_dir} is from a {found} run; this run is {expected}")
        self.load_state_dict(state)

    # -- the loop ------------------------------------------------------------------------------------
    def train(self) -> list[SettingResult]:
        """Runs the remaining iterations; returns the last evaluation's per-setting results."""
        self._log_pending()
        try:
            while self.counters.iteration < self.iterations:
                start = time.perf_counter()
                scalars, results = self._iteration(self.counters.iteration)
                self.counters.seconds += time.perf_counter() - start
                scalars["time/seconds"] = self.counters.seconds
                self.counters.history.append({"scalars": scalars, "results": [r.as_dict() for r in results]})
                self.counters.iteration += 1
                save_checkpoint(self.run_dir, self.state_dict())
                self._log_pending()
        finally:
            self.close()
        last = self.counters.history[-1]["results"] if self.counters.history else []
        return [SettingResult(**row) for row in last]

    def _iteration(self, iteration: int) -> tuple[dict[str, float], list[SettingResult]]:
        scalars = self._collect(iteration)
        fit_normalizers(self.model, self.buffer[: len(self.buffer)], self.env_factory.history_len)
        scalars.update(self._train_epochs(iteration))
        results = self._evaluate(iteration)
        scalars.update(summarize(results))
        return scalars, results

    def _collect(self, iteration: int) -> dict[str, float]:
        env = self._collection_env_built()
        env.set_seed(self._env_seed(iteration))
        policy = RandomPolicy(env.action_spec) if iteration == 0 else self.planner
        self.planner.reset_plans()
        steps_per_batch = self.collect_chunk * self.env_factory.num_workers
        collector = Collector(
            env,
            policy,
            frames_per_batch=steps_per_batch,
            total_frames=self.frames_per_iteration,
            auto_register_policy_transforms=False,  # the planner reads episode starts from history_mask
        )
        batches = []
        with tqdm(
            total=self.frames_per_iteration,
            desc=f"iter {iteration}: collecting ({'random' if iteration == 0 else 'planner'})",
            disable=not self.progress,
            leave=False,
        ) as bar:
            for batch in collector:
                batches.append(batch.exclude(*_NOT_STORED))
                bar.update(batch.numel())
        collector.shutdown(close_env=False)
        data = self._as_stored_steps(batches)
        self.buffer.extend(data)
        self.counters.frames += data.numel()
        reward = data["next", "reward"]
        episodes = data["next", "done"].sum().clamp_min(1)
        return {
            "collect/frames": float(self.counters.frames),
            "collect/reward_per_step": float(reward.mean()),
            "collect/return_per_episode": float(reward.sum() / episodes),
        }

    def _as_stored_steps(self, batches: list[TensorDictBase]) -> TensorDictBase:
        """Concatenates one iteration's batches in time, env by env, so every trajectory is contiguous
        in storage (what ``SliceSampler`` needs), and makes trajectory ids unique across iterations."""
        time_dim = batches[0].batch_dims - 1
        data = torch.cat(batches, dim=time_dim).reshape(-1)
        traj_ids = data.get(keys.TRAJ_IDS)
        data.set(keys.TRAJ_IDS, traj_ids - traj_ids.min() + self.counters.next_traj_id)
        self.counters.next_traj_id = int(data.get(keys.TRAJ_IDS).max()) + 1
        return data

    def _train_epochs(self, iteration: int) -> dict[str, float]:
        steps = self.epochs * math.ceil(len(self.buffer) / self.batch_size)
        sums: dict[str, float] = {}
        for _ in tqdm(
            range(steps), desc=f"iter {iteration}: training", disable=not self.progress, leave=False
        ):
            for name, value in self._update(self.sampler.sample(), iteration).items():
                sums[name] = sums.get(name, 0.0) + value
        self.counters.gradient_steps += steps
        scalars = {f"train/{name}": total / max(steps, 1) for name, total in sums.items()}
        scalars["train/gradient_steps"] = float(self.counters.gradient_steps)
        return scalars

    def _update(self, batch: TensorDictBase, iteration: int) -> dict[str, float]:
        """One step of Algorithm 1: φ ← φ − α∇L_NCE, then (φ, ϕ) ← (φ, ϕ) − α∇L_pred."""
        loss = self.model.loss
        out: dict[str, float] = {}
        if loss.infonce_loss is not None:
            infonce = loss.infonce_weight * loss.infonce_loss(batch)["loss_infonce"]
            self._check_finite("loss_infonce", infonce, iteration)
            self.encoder_optimizer.zero_grad()
            infonce.backward()
            self.encoder_optimizer.step()
            out["loss_infonce"] = float(infonce.detach())
        prediction = loss.prediction_weight * loss.prediction_loss(batch)["loss_prediction"]
        self._check_finite("loss_prediction", prediction, iteration)
        for optimizer in self._optimizers().values():
            optimizer.zero_grad()
        prediction.backward()
        for optimizer in self._optimizers().values():
            optimizer.step()
        out["loss_prediction"] = float(prediction.detach())
        return out

    def _check_finite(self, name: str, value: Tensor, iteration: int) -> None:
        if not bool(torch.isfinite(value)):
            raise NonFiniteLossError(
                f"{name} became {float(value)} in iteration {iteration}; the run stopped and kept its "
                f"last good checkpoint ({self.counters.iteration} iterations) in {self.run_dir}"
            )

    def _evaluate(self, iteration: int) -> list[SettingResult]:
        env = self._evaluation_env_built()
        env.set_seed(self.seed + 1_000_003)  # the same initial states at every iteration
        self.planner.reset_plans()
        split_of = ["train"] * len(self._train_settings) + ["test"] * len(self._test_settings)
        selector = self.planner.select_heads if self.planner.adaptive else None
        results = evaluate_settings(
            env,
            self.planner,
            split_of,
            self.info.confounder_space.names,
            self.env_factory.episode_len,
            self.model.dynamics,
            self.model.context_encoder,
            self.prediction_horizon,
            head_selector=selector,
            progress=self.progress,
            description=f"iter {iteration}: evaluating {len(split_of)} settings",
        )
        self.planner.reset_plans()
        return results

    def _env_seed(self, iteration: int) -> int:
        # A seed per (run seed, iteration): a resumed run's envs draw what the uninterrupted run drew.
        return self.seed * 100_003 + iteration * 7919

    def _collection_env_built(self) -> EnvBase:
        if self._collection_env is None:
            self._collection_env = self.env_factory.collection_env("train")
        return self._collection_env

    def _evaluation_env_built(self) -> EnvBase:
        if self._evaluation_env is None:
            self._evaluation_env = self.env_factory.evaluation_env(self._train_settings + self._test_settings)
        return self._evaluation_env

    def _log_pending(self) -> None:
        """Logs the iterations the checkpoint holds but the loggers have not seen (after a kill between
        the two), so a resumed run's logs have every iteration exactly once."""
        marker = self.run_dir / CHECKPOINT_DIR / "logged_iterations"
        logged = int(marker.read_text()) if marker.is_file() else 0
        if self.logger is not None:
            for index in range(logged, len(self.counters.history)):
                self.logger.log(self.counters.history[index]["scalars"], step=index)
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.write_text(str(len(self.counters.history)))

    def close(self) -> None:
        for env in (self._collection_env, self._evaluation_env):
            if env is not None and not env.is_closed:
                env.close()
        self._collection_env = self._evaluation_env = None
