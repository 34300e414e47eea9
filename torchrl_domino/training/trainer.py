"""What the recipes' two trainers share: built from a config, a run directory, envs built once and closed
together, evaluation settings, the checkpoint's identity check and the run's summary.

:class:`~torchrl_domino.training.ModelBasedTrainer` (Algorithm 1) and
:class:`~torchrl_domino.training.PPOTrainer` (Algorithm 2) subclass :class:`Trainer`. The entry point
(``python -m torchrl_domino.train``) builds whichever ``algo._target_`` names through its
:meth:`Trainer.from_config`, so a new trainer plugs in by subclassing, without a registry.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, ClassVar

from omegaconf import DictConfig
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_domino.training.envs import DominoEnvFactory, evaluation_settings
from torchrl_domino.training.evaluation import SettingResult, evaluate_settings
from torchrl_domino.training.evaluation_summary import summarize
from torchrl_domino.training.run.checkpoint import load_checkpoint, save_checkpoint
from torchrl_domino.training.run.logged_history import log_pending
from torchrl_domino.training.run.logger import RunLogger


class Trainer:
    """The common base of the recipes' trainers.

    Args:
        env_factory: builds the collection and evaluation envs.
        logger: where scalars go (``None``: nowhere).
        run_dir: the run directory; checkpoints go to ``run_dir/checkpoints``.
        seed: the run's seed.
        progress: show tqdm bars.

    Subclasses set :attr:`kind` (the checkpoint's ``"kind"``), :attr:`log_step_key` and
    :attr:`config_groups`, keep their
    counters in ``counters`` (a dataclass whose fields are the run's summary, with the evaluation
    ``history``) and implement :meth:`from_config`, ``train``, ``resume`` and ``state_dict``.
    """

    kind: ClassVar[str]
    #: the history entries' key that is their logging step (``None``: the entry's index)
    log_step_key: ClassVar[str | None] = None
    #: the root config's groups that ``from_config`` reads; an override of another one is refused
    config_groups: ClassVar[tuple[str, ...]] = ("env", "encoder", "dynamics", "loss", "planner", "algo")

    def __init__(
        self,
        env_factory: DominoEnvFactory,
        logger: RunLogger | None,
        run_dir: str | Path,
        seed: int,
        progress: bool,
    ) -> None:
        self.env_factory = env_factory
        self.logger = logger
        self.run_dir = Path(run_dir)
        self.seed = seed
        self.progress = progress
        self.info = env_factory.info()
        self._envs: dict[str, EnvBase] = {}

    @classmethod
    def from_config(cls, cfg: DictConfig, run_dir: Path, resuming: bool) -> Trainer:
        """Instantiates every component of ``cfg`` (each from its ``_target_``) into this trainer."""
        raise NotImplementedError(f"{cls.__name__} does not say how a config builds it")

    # -- envs ----------------------------------------------------------------------------------------
    def cached_env(self, name: str, build: Callable[[], EnvBase]) -> EnvBase:
        """The env called ``name``, built on first use; :meth:`close` closes every one."""
        if name not in self._envs:
            self._envs[name] = build()
        return self._envs[name]

    def close(self) -> None:
        for env in self._envs.values():
            if not env.is_closed:
                env.close()
        self._envs = {}

    def settings(self, train_count: int | None, test_count: int | None) -> dict[str, list[Any]]:
        """The settings an evaluation runs, per split: ``count`` spread over the split (``None``: all)."""
        space = self.info.confounder_space
        return {
            "train": evaluation_settings(space, "train", train_count),
            "test": evaluation_settings(space, "test", test_count),
        }

    # -- model-free evaluation -----------------------------------------------------------------------
    def evaluate_policy(
        self,
        env: EnvBase,
        policy: Callable[[TensorDictBase], TensorDictBase],
        train_settings: Sequence[Any],
        test_settings: Sequence[Any],
        seed: int | None = None,
    ) -> list[SettingResult]:
        """One episode of the deterministic ``policy`` in each env of ``env`` (one per setting, train
        first), seeded the same at every evaluation (``seed``: another episode's start, for analyses);
        no model, so no prediction errors."""
        env.set_seed(self.seed + 1_000_003 if seed is None else seed)
        split_of = ["train"] * len(train_settings) + ["test"] * len(test_settings)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return evaluate_settings(
                env,
                policy,
                split_of,
                self.info.confounder_space.names,
                self.env_factory.episode_len,
                dynamics=None,
                context_encoder=None,
                prediction_horizon=0,
                progress=self.progress,
                description=f"evaluating {len(split_of)} settings at {self.counters.frames} frames",
            )

    def record_evaluation(
        self, results: Sequence[SettingResult], start: float, scalars: dict[str, float] | None = None
    ) -> float:
        """Appends an evaluation at ``counters.frames`` to ``counters.history`` (its scalars beside the
        training ``scalars``; time since ``start`` added to ``counters.seconds``), then checkpoints and
        logs; returns the clock to time from next."""
        self.counters.seconds += time.perf_counter() - start
        scalars = {**(scalars or {}), **summarize(results)}
        scalars["collect/frames"] = float(self.counters.frames)
        scalars["time/seconds"] = self.counters.seconds
        self.counters.history.append(
            {"frames": self.counters.frames, "scalars": scalars, "results": [r.as_dict() for r in results]}
        )
        self.checkpoint_and_log()
        return time.perf_counter()

    # -- checkpoints and summary ---------------------------------------------------------------------
    def identity(self) -> dict[str, Any]:
        """What a checkpoint must match to be resumed by this trainer (saved in every checkpoint): the
        kind of run, the env, and what its ``mass`` scales."""
        return {"kind": self.kind, "env_id": self.info.env_id, "mass_scales": self.env_factory.mass_scales}

    def load_own_checkpoint(self) -> dict[str, Any]:
        """``run_dir``'s last checkpoint, after checking that it is this kind of run on this env (a key
        a checkpoint predates, such as ``mass_scales`` before 2026-12-25, is not checked)."""
        state = load_checkpoint(self.run_dir)
        expected = {key: value for key, value in self.identity().items() if key in state}
        found = {key: state[key] for key in expected}
        if found != expected:
            raise ValueError(f"checkpoint in {self.run_dir} is from a {found} run; this run is {expected}")
        return state

    def log_pending(self) -> None:
        """Logs the history entries that have not reached the loggers yet (all of them: none)."""
        log_pending(self.run_dir, self.logger, self.counters.history, step_key=self.log_step_key)

    def checkpoint_and_log(self) -> None:
        """Saves the checkpoint, then logs: in this order, so that a kill between the two loses no
        scalars (the resumed run's :meth:`log_pending` logs them) and none is logged twice."""
        save_checkpoint(self.run_dir, self.state_dict())
        self.log_pending()

    def summary(self) -> dict[str, Any]:
        """The counters that ``results.json`` records."""
        return dict(self.counters.__dict__)

    def compute_dtypes(self) -> dict[str, str]:
        """The dtype each part computes in and why (``{"planner": "auto: float32, this CPU has no native
        bf16"}``), for the run header and ``results.json``; empty where the trainer chooses none."""
        return {}
