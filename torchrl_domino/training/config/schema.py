"""The recipes' schemas: a dataclass per config node, registered in Hydra's ``ConfigStore``.

Each YAML under ``recipes/`` names its schema first in its defaults list, or its ``_base`` does
(``defaults: [_schema, _self_]``, Hydra's "Structured Config schema" pattern), so OmegaConf refuses an
unknown key or a value of the wrong type while Hydra composes the config, for ``python -m
torchrl_domino.train`` and the compose API alike. The values stay in the YAML files (a field has no
default: OmegaConf makes it ``???`` until the YAML sets it); a schema says which keys a node has and
what they hold. Hydra's ``instantiate`` passes every field to the ``_target_``, so each dataclass lists
exactly the keys of its YAML, typed as that constructor's argument.

OmegaConf converts what it can (an int for a float, ``1`` or ``"yes"`` for a bool) and refuses the rest;
``null`` passes only where the type says ``| None``. A field may hold an interpolation
(``${env.env_id}``, ``${domino_paper_ppo_frames:...}``): OmegaConf checks its type when the value is
read, after the resolver ran. The schemas are named ``_schema*``, like the ``_base`` files: parts of
options, not options to pick.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hydra.core.config_store import ConfigStore


@dataclass(kw_only=True)
class Target:
    """A node Hydra's ``instantiate`` builds."""

    _target_: str


@dataclass(kw_only=True)
class Instantiable(Target):
    """A node the trainer completes (``_partial_``: the env's sizes, the run's seed)."""

    _partial_: bool


@dataclass(kw_only=True)
class RootConfig:
    """``config.yaml``'s own keys; the groups' nodes are typed by their options' schemas."""

    seed: int
    progress: bool
    resume: str | None  # a run directory
    overwrite: bool
    budget: str  # the budget group's choice (budget/<name>.yaml)
    env: Any
    encoder: Any
    dynamics: Any
    loss: Any
    planner: Any
    algo: Any
    logger: Any


@dataclass(kw_only=True)
class EnvConfig(Target):
    """``torchrl_domino.training.DominoEnvFactory`` (``env/_base.yaml`` and a domino env id)."""

    env_id: str
    episode_len: int
    history_len: int
    num_envs: int
    mass_scales: str  # "mass_and_inertia" or "body_mass" (MuJoCo envs); DominoEnvFactory checks it


@dataclass(kw_only=True)
class MujocoEnvConfig(EnvConfig):
    """``env/mujoco.yaml``: any gymnasium MuJoCo id, confounder name -> scales (the factory checks the
    names, so an added one gets its own message)."""

    gym_id: str
    train: dict[str, list[float]] | None
    test: dict[str, list[float]] | None


@dataclass(kw_only=True)
class ContextEncoderConfig(Instantiable):
    """``torchrl_domino.modules.ContextEncoder`` with ``architecture=mlp`` (``encoder/mlp.yaml``)."""

    architecture: str
    history_len: int
    context_dim: int
    hidden_sizes: list[int]


@dataclass(kw_only=True)
class SetEncoderConfig(ContextEncoderConfig):
    """``ContextEncoder`` with ``architecture=set``: its ``set_options`` (``encoder/set.yaml``)."""

    slot_hidden_sizes: list[int]
    slot_features: int
    pooling: str


@dataclass(kw_only=True)
class OracleEncoderConfig(Instantiable):
    """``torchrl_domino.modules.OracleContextEncoder`` (``encoder/oracle.yaml``)."""

    env_id: str
    history_len: int


@dataclass(kw_only=True)
class NoEncoderConfig:
    """No encoder (``encoder/none.yaml``): the history length ``HistoryStack`` still uses."""

    source: str
    history_len: int


@dataclass(kw_only=True)
class RunEncoderConfig(NoEncoderConfig):
    """A model-based run's frozen encoder (``encoder/checkpoint.yaml``, ``encoder=<run_dir>``)."""

    run_dir: str


@dataclass(kw_only=True)
class DynamicsConfig(Instantiable):
    """``torchrl_domino.modules.ContextualDynamics`` (``dynamics/mlp.yaml``)."""

    hidden_size: int
    depth: int
    ensemble_size: int


@dataclass(kw_only=True)
class LossConfig(Instantiable):
    """``torchrl_domino.objectives.build_context_model`` (``loss/_base.yaml`` and a preset)."""

    preset: str
    trajectory_temperature: float
    context_temperature: float
    cross_estimator: str
    cross_weight: float
    negatives: str
    positives: str | None
    infonce_weight: float
    prediction_weight: float


@dataclass(kw_only=True)
class RIALossConfig(LossConfig):
    """The ``ria`` preset's relational intervention loss (``loss/ria.yaml``)."""

    relation_temperature: float
    relation_weight: float
    intervention_samples: int | None


@dataclass(kw_only=True)
class PlannerConfig(Instantiable):
    """``torchrl_domino.planners.ContextCEMPlanner`` (``planner/cem.yaml``, ``planner/icem.yaml``)."""

    horizon: int
    population: int
    num_elites: int
    iterations: int
    momentum: float
    init_var: float
    num_particles: int | None
    particle_noise: bool
    optimizer: str
    noise_beta: float
    keep_elite_frac: float
    population_decay: float
    keep_best: bool
    adaptive: bool
    adaptive_window: int | None
    compute_dtype: str | None


@dataclass(kw_only=True)
class EncoderUpdateConfig:
    """What Algorithm 1's encoder update reads, in both recipes."""

    epochs: int
    batch_size: int
    lr: float
    num_negatives: int
    future_len: int
    episodes_per_setting: int
    min_history: int


@dataclass(kw_only=True)
class ModelBasedConfig(EncoderUpdateConfig, Instantiable):
    """``torchrl_domino.training.ModelBasedTrainer`` (``algo/mb.yaml``)."""

    iterations: int
    trajectories_per_iteration: int
    compute_dtype: str | None
    dynamics_weight_decays: list[float]
    encoder_weight_decays: list[float]
    eval_train_settings: int | None
    eval_test_settings: int | None
    interim_eval_train_settings: int | None
    interim_eval_test_settings: int | None
    prediction_horizon: int
    eval_episode_len: int | None
    collect_chunk: int


@dataclass(kw_only=True)
class PPOConfig(Instantiable):
    """``torchrl_domino.training.PPOTrainer`` (``algo/ppo.yaml``'s ``algo``)."""

    total_frames: int
    rollout_len: int
    epochs: int
    minibatches: int
    lr: float
    gamma: float
    lmbda: float
    entropy_coeff: float
    loss: str
    hidden_sizes: list[int]
    max_grad_norm: float | None
    normalize_inputs: bool
    scale_rewards: bool
    eval_every: int
    eval_train_settings: int | None
    eval_test_settings: int | None
    interim_eval_train_settings: int | None
    interim_eval_test_settings: int | None
    full_eval_every: int
    full_eval_last: int


@dataclass(kw_only=True)
class PretrainConfig(EncoderUpdateConfig, Target):
    """``torchrl_domino.training.EncoderPretraining`` (``algo/ppo.yaml``'s ``pretrain``)."""

    episodes: int


@dataclass(kw_only=True)
class PPORootConfig(RootConfig):
    """``algo/ppo.yaml`` (``@package _global_``): the PPO trainer and the pre-training stage beside it.
    Merged at the root, this subclass adds ``pretrain`` to it, which ``algo=mb`` has not."""

    algo: PPOConfig
    pretrain: PretrainConfig


@dataclass(kw_only=True)
class PEARLConfig(Instantiable):
    """``torchrl_domino.training.PEARLTrainer`` (``algo/pearl.yaml``'s ``algo``)."""

    total_frames: int
    latent_dim: int
    hidden_sizes: list[int]
    encoder_hidden_sizes: list[int]
    meta_batch: int
    batch_size: int
    embedding_batch_size: int
    tasks_per_iteration: int
    initial_steps: int
    prior_steps: int
    posterior_steps: int
    train_steps_per_iteration: int
    lr: float
    gamma: float
    tau: float
    reward_scale: float
    kl_weight: float
    alpha: float
    eval_every: int
    eval_train_settings: int | None
    eval_test_settings: int | None


@dataclass(kw_only=True)
class PEARLRootConfig(RootConfig):
    """``algo/pearl.yaml`` (``@package _global_``): the PEARL trainer (and ``env``'s episode length)."""

    algo: PEARLConfig


@dataclass(kw_only=True)
class LoggerConfig(Instantiable):
    """``torchrl_domino.training.RunLogger`` (``logger/*.yaml``; ``offline`` and ``project`` for wandb)."""

    wandb: bool
    csv: bool


@dataclass(kw_only=True)
class WandbLoggerConfig(LoggerConfig):
    """``RunLogger`` with wandb on (``logger/wandb_offline.yaml``)."""

    offline: bool
    project: str


# (group, name) -> schema; the YAMLs name these in their defaults lists.
SCHEMAS: dict[tuple[str | None, str], type] = {
    (None, "_schema"): RootConfig,
    ("env", "_schema"): EnvConfig,
    ("env", "_schema_mujoco"): MujocoEnvConfig,
    ("encoder", "_schema_mlp"): ContextEncoderConfig,
    ("encoder", "_schema_set"): SetEncoderConfig,
    ("encoder", "_schema_oracle"): OracleEncoderConfig,
    ("encoder", "_schema_none"): NoEncoderConfig,
    ("encoder", "_schema_run"): RunEncoderConfig,
    ("dynamics", "_schema"): DynamicsConfig,
    ("loss", "_schema"): LossConfig,
    ("loss", "_schema_ria"): RIALossConfig,
    ("planner", "_schema"): PlannerConfig,
    ("algo", "_schema_mb"): ModelBasedConfig,
    ("algo", "_schema_ppo"): PPORootConfig,
    ("algo", "_schema_pearl"): PEARLRootConfig,
    ("logger", "_schema"): LoggerConfig,
    ("logger", "_schema_wandb"): WandbLoggerConfig,
}


def register_schemas() -> None:
    """Stores every schema in Hydra's ``ConfigStore`` (idempotent: a second call replaces them)."""
    store = ConfigStore.instance()
    for (group, name), schema in SCHEMAS.items():
        store.store(group=group, name=name, node=schema)
