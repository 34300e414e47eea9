"""A finished (or killed) run, loaded back from its directory: the trainer its saved config builds, with
the final checkpoint's weights.

Nothing is re-implemented: ``.hydra/config.yaml`` goes through :func:`torchrl_domino.train.build_trainer`
(with logging switched off, so loading writes nothing into the run directory) and the checkpoint's
state dicts go into the modules that builds. The run's evaluation history comes from the same checkpoint
(``results.json`` is written from the same counters at the end of a run; a killed run has none).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from hydra.errors import InstantiationException
from omegaconf import DictConfig, OmegaConf
from torch import nn
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, RandomPolicy, set_exploration_type

from torchrl_domino.training.envs import DominoEnvFactory, EnvInfo
from torchrl_domino.training.evaluation import HeadSelector
from torchrl_domino.training.model_based.trainer import ModelBasedTrainer
from torchrl_domino.training.ppo.trainer import PPOTrainer
from torchrl_domino.training.run.checkpoint import CheckpointError, checkpoint_path, load_checkpoint

CONFIG_FILE = Path(".hydra") / "config.yaml"
POLICIES = ("run", "random")  # the run's own policy (CEM planner or PPO actor), or random actions
KINDS = {"model_based": "model-based", "ppo": "PPO"}
# Logging off: a loaded run must not open (or resume) wandb, nor append to the run's CSV files.
_NO_LOGGER = {
    "_target_": "torchrl_domino.training.RunLogger",
    "_partial_": True,
    "wandb": False,
    "csv": False,
}


# PPO options added after runs had been saved; a saved config without them ran with them off.
_PPO_OPTIONS_ADDED_OFF = ("normalize_inputs", "scale_rewards")


class AnalysisError(ValueError):
    """Bad input to the analysis: not a run directory, a bad option. The message names the value."""


def check_run_dir(run_dir: str | Path) -> Path:
    """``run_dir`` resolved, if it is a run directory with a config and a checkpoint; else a one-line
    :class:`AnalysisError` (or :class:`CheckpointError`) naming it. Reads nothing heavy."""
    path = Path(run_dir).expanduser().resolve()
    if not path.exists():
        raise AnalysisError(f"run directory {run_dir} does not exist")
    if not path.is_dir():
        raise AnalysisError(f"{run_dir} is not a directory; pass the directory of a run")
    if not (path / CONFIG_FILE).is_file():
        raise AnalysisError(
            f"{run_dir} is not a torchrl_domino run directory: no {CONFIG_FILE} "
            "(python -m torchrl_domino.train writes one into hydra.run.dir)"
        )
    if not checkpoint_path(path).is_file():
        raise CheckpointError(
            f"{run_dir} has no checkpoint at {checkpoint_path(path)}; a run writes one at the end of each "
            "iteration (model-based) or update (PPO)"
        )
    return path


@dataclass
class LoadedRun:
    """A run rebuilt from its directory, ready to act and to be measured.

    Attributes:
        run_dir: the run directory.
        cfg: its saved config (``.hydra/config.yaml``).
        kind: ``"model_based"`` or ``"ppo"``.
        method: ``domino``, ``mino``, …, ``none`` (model-based) or ``ppo+<encoder>``.
        trainer: the :class:`ModelBasedTrainer` or :class:`PPOTrainer` the config builds, weights loaded.
        context_encoder: g_φ (``None``: the run has no context, e.g. ``loss=none`` or plain PPO).
        dynamics: f_ϕ (``None`` for PPO runs).
        history: the run's evaluation history (one entry per evaluation: ``scalars``, ``results``).
        step_key: the history's logging step: ``None`` (entry index, model-based) or ``"frames"`` (PPO).
    """

    run_dir: Path
    cfg: DictConfig
    kind: str
    method: str
    trainer: ModelBasedTrainer | PPOTrainer
    context_encoder: nn.Module | None
    dynamics: nn.Module | None
    history: list[dict[str, Any]]
    step_key: str | None

    @property
    def env_factory(self) -> DominoEnvFactory:
        return self.trainer.env_factory

    @property
    def info(self) -> EnvInfo:
        return self.trainer.info

    @property
    def confounder_names(self) -> tuple[str, ...]:
        return tuple(self.info.confounder_space.names)

    @property
    def prediction_horizon(self) -> int:
        """The multi-step horizon of the run's prediction error (``algo.prediction_horizon``)."""
        return int(getattr(self.trainer, "prediction_horizon", 0) or 0)

    @property
    def head_selector(self) -> HeadSelector | None:
        """The planner's adaptive head choice, as the run's evaluation scores predictions; ``None`` for a
        non-adaptive planner or a PPO run."""
        planner = getattr(self.trainer, "planner", None)
        return planner.select_heads if planner is not None and planner.adaptive else None

    @property
    def wandb_enabled(self) -> bool:
        """Whether the run's logger wrote a wandb run (``logger=wandb_offline``)."""
        return bool(self.cfg.logger.get("wandb", False))

    def last_step(self) -> int:
        """The logging step of the run's last history entry (-1 when there is none)."""
        if not self.history:
            return -1
        return len(self.history) - 1 if self.step_key is None else int(self.history[-1][self.step_key])

    def describe(self) -> str:
        """One line: ``domino on domino_envs/Pendulum-m-l-v0 (model-based, 5 evaluations, 6000 frames)``."""
        frames = self.history[-1]["scalars"].get("collect/frames") if self.history else None
        shown = f", {frames:.0f} frames" if frames is not None else ""
        evaluations = f"{len(self.history)} evaluations{shown}"
        return f"{self.method} on {self.info.env_id} ({KINDS[self.kind]}, {evaluations})"

    def evaluation_env(self, settings: Sequence[Mapping[str, float]]) -> EnvBase:
        """One env per setting (``batch_size [len(settings)]``), as the run's evaluation builds it (with
        PPO's ``ContextTransform`` when the run has an encoder)."""
        env = self.env_factory.evaluation_env(settings)
        return self.trainer.with_context(env) if isinstance(self.trainer, PPOTrainer) else env

    @contextlib.contextmanager
    def acting(self, policy: str, env: EnvBase, seed: int = 0) -> Iterator[Callable]:
        """The policy to roll out in ``env``: ``"run"`` (the CEM planner, warm starts reset, or PPO's
        deterministic actor) or ``"random"`` (uniform actions)."""
        if policy not in POLICIES:
            raise AnalysisError(f"policy={policy!r} is not allowed; choose one of {', '.join(POLICIES)}")
        torch.manual_seed(seed)
        if policy == "random":
            yield RandomPolicy(env.action_spec)
        elif isinstance(self.trainer, ModelBasedTrainer):
            self.trainer.planner_generator.manual_seed(seed + 1)
            self.trainer.planner.reset_plans()
            try:
                yield self.trainer.planner
            finally:
                self.trainer.planner.reset_plans()
        else:
            with set_exploration_type(ExplorationType.DETERMINISTIC):
                yield self.trainer.actor

    def close(self) -> None:
        """Closes the envs the trainer built."""
        self.trainer.close()


def _unwrap(error: BaseException) -> BaseException:
    while isinstance(error, InstantiationException) and error.__cause__ is not None:
        error = error.__cause__
    return error


def planner_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``["population=1000", "iterations=10"]`` as ``{"population": 1000, "iterations": 10}`` (values
    parsed as OmegaConf parses a dotlist). Raises :class:`AnalysisError` naming a bad item."""
    parsed = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise AnalysisError(f"planner override {item!r} is not KEY=VALUE (e.g. population=1000)")
        parsed[key.strip()] = OmegaConf.from_dotlist([f"value={value}"])["value"]
    return parsed


def _apply_planner(build_cfg: DictConfig, planner: Mapping[str, Any], kind: str, run_dir: str | Path) -> None:
    # Only the planner's keys: they change how a trained model is used and hold no weights, so the
    # checkpoint still fits; any other key (the model's sizes) would not.
    if not planner:
        return
    if kind != "model_based":
        raise AnalysisError(f"{run_dir} is a {KINDS[kind]} run; planner overrides need a model-based run")
    saved = build_cfg.planner
    allowed = [key for key in saved if not key.startswith("_")]
    for key, value in planner.items():
        if key not in allowed:
            raise AnalysisError(
                f"planner key {key!r} is not in the run's planner; allowed: {', '.join(allowed)}"
            )
        saved[key] = value


def load_run(run_dir: str | Path, planner: Mapping[str, Any] | None = None) -> LoadedRun:
    """Rebuilds the run in ``run_dir`` from its saved config and loads its last checkpoint.

    ``planner`` replaces keys of the run's saved planner config (``{"population": 1000}``), to act with
    the trained model under other CEM settings; the run directory is not changed.

    Raises :class:`AnalysisError` / :class:`CheckpointError` (one line, naming the path) for a directory
    that is not a run, has no readable checkpoint, or whose checkpoint does not fit its config, and for
    a planner key the run's planner does not have.
    """
    from torchrl_domino.train import build_trainer  # the entry point's builder; imports Hydra's app

    path = check_run_dir(run_dir)
    state = load_checkpoint(path)
    kind = state.get("kind")
    if kind not in KINDS:
        raise CheckpointError(
            f"checkpoint {checkpoint_path(path)} is from a {kind!r} run; expected one of {list(KINDS)}"
        )
    cfg = OmegaConf.load(path / CONFIG_FILE)
    build_cfg = cfg.copy()
    if kind == "ppo":
        for key in _PPO_OPTIONS_ADDED_OFF:  # a run saved before they existed ran without them
            build_cfg.algo.setdefault(key, False)
    build_cfg.logger = _NO_LOGGER
    build_cfg.progress = False
    _apply_planner(build_cfg, planner or {}, kind, run_dir)
    try:
        trainer = build_trainer(build_cfg, path, resuming=True)
    except (ValueError, TypeError, KeyError, InstantiationException) as error:
        overridden = f" with planner overrides {dict(planner)}" if planner else ""
        raise AnalysisError(
            f"cannot rebuild the run in {run_dir} from {CONFIG_FILE}{overridden}: {_unwrap(error)}"
        ) from None
    expected = {"model_based": ModelBasedTrainer, "ppo": PPOTrainer}[kind]
    if not isinstance(trainer, expected):
        trainer.close()
        raise AnalysisError(
            f"{run_dir}: its config builds a {type(trainer).__name__}, its checkpoint is {kind!r}"
        )
    try:
        if isinstance(trainer, ModelBasedTrainer):
            trainer.load_modules(state["modules"])
            model = trainer.model
            encoder, dynamics, method, step_key = model.context_encoder, model.dynamics, state["preset"], None
        else:
            trainer.load_policy(state)
            info = state.get("encoder_info", {})
            label = info.get("preset", info.get("source", "none"))
            encoder, dynamics, method, step_key = trainer.encoder, None, f"ppo+{label}", "frames"
    except (RuntimeError, KeyError) as error:
        trainer.close()
        first = str(error).strip().splitlines()[0]
        raise AnalysisError(
            f"checkpoint {checkpoint_path(path)} does not fit {CONFIG_FILE}: {first}"
        ) from None
    for module in (encoder, dynamics):
        if module is not None:
            module.eval()
    history = list(state["counters"].get("history", []))
    return LoadedRun(path, cfg, kind, method, trainer, encoder, dynamics, history, step_key)


def run_names(run_dirs: Sequence[str | Path]) -> list[str]:
    """A table's name of each run: its directory's name, or ``run<i>:<name>`` where two share one."""
    names = [Path(d).name for d in run_dirs]
    return names if len(set(names)) == len(names) else [f"run{i}:{n}" for i, n in enumerate(names)]
