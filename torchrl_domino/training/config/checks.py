"""Command-line overrides, checked before Hydra runs anything: one-line errors naming the bad value.

Hydra's own messages for a wrong option or key span several lines and arrive after the run directory
exists; these checks compose the config first (Hydra's compose API, no side effects) and name the value
and what is allowed. Keys and types are the schemas' (:mod:`torchrl_domino.training.config.schema`):
OmegaConf refuses an unknown key or a value of the wrong type while Hydra composes, and
:func:`compose_config` turns its multi-line error into one line, with the recipe's value beside it.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import itertools
import math
import re
import types
import typing
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from hydra.errors import HydraException
from hydra.utils import get_class
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException, ValidationError

from torchrl_domino.data.shared_factors import check_positives, check_shared_factor_space
from torchrl_domino.objectives.cross_estimators import check_cross_estimator, check_cross_weight
from torchrl_domino.objectives.infonce import check_negatives
from torchrl_domino.planners.optimizer import (
    check_keep_elite_frac,
    check_noise_beta,
    check_optimizer,
    check_population_decay,
)
from torchrl_domino.training.config.groups import CONFIG_NAME, GROUPS, RECIPES_DIR
from torchrl_domino.training.config.resolvers import register_resolvers
from torchrl_domino.training.config.schema import register_schemas
from torchrl_domino.training.envs import confounded_env_id, env_info, require_reward_fn
from torchrl_domino.utils.compute_dtype import check_compute_dtype

register_resolvers()  # the recipes' ${domino_...:...} interpolations
register_schemas()  # the recipes' defaults lists name them: Hydra finds them in its ConfigStore


# hydra/launcher options → (the module it needs, the extra that installs it).
LAUNCHERS = {
    "basic": (None, None),
    "joblib": ("hydra_plugins.hydra_joblib_launcher", None),
    "submitit_local": ("hydra_plugins.hydra_submitit_launcher", "slurm"),
    "submitit_slurm": ("hydra_plugins.hydra_submitit_launcher", "slurm"),
    "ray": ("ray", "ray"),
}


class ConfigError(ValueError):
    """A bad override: unknown option or key, or a value of the wrong type."""


def group_options(group: str) -> list[str]:
    """The options of a config group: the YAML files in ``recipes/<group>/``, but for the ``_base``
    files that options share (``defaults: [_base]``)."""
    return sorted(path.stem for path in (RECIPES_DIR / group).glob("*.yaml") if not path.stem.startswith("_"))


def _compose(overrides: Sequence[str]) -> DictConfig:
    if GlobalHydra.instance().is_initialized():  # e.g. called from inside a running Hydra app
        GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(RECIPES_DIR), version_base="1.3"):
        return compose(config_name=CONFIG_NAME, overrides=list(overrides))


def compose_config(overrides: Sequence[str] = ()) -> DictConfig:
    """The config these overrides give, composed (and checked against the schemas) without running
    anything; Hydra's and OmegaConf's errors become a one-line :class:`ConfigError`."""
    try:
        return _compose(overrides)
    except HydraException as error:
        missing = re.search(r"Could not find 'algo_budget/([^']+)'", str(error))
        if missing:  # a budget another algo has: the budgets this algo has, in one line
            raise ConfigError(_budget_not_for_algo(missing.group(1))) from error
        cause = error.__cause__
        refused = isinstance(cause, OmegaConfBaseException) and getattr(cause, "full_key", None)
        raise ConfigError((refused and _schema_message(cause, overrides)) or _one_line(error)) from error


def _budget_not_for_algo(algo_budget: str) -> str:
    """``algo_budget/<algo>_<budget>`` is missing: which budgets ``algo`` has (``budget=official`` and the
    ablation cells are model-based only)."""
    algos = sorted(group_options("algo"), key=len, reverse=True)
    algo = next((a for a in algos if algo_budget.startswith(f"{a}_")), None)
    if algo is None:  # not <algo>_<budget>: Hydra's own words
        return f"Could not find 'algo_budget/{algo_budget}'"
    budget = algo_budget.removeprefix(f"{algo}_")
    have = sorted(
        o.removeprefix(f"{algo}_") for o in group_options("algo_budget") if o.startswith(f"{algo}_")
    )
    return f"budget={budget} has no sizes for algo={algo}; choose one of {', '.join(have)}"


def _one_line(error: Exception) -> str:
    """Hydra's first line, and the next where the first only says what follows (a recipe's own error:
    ``In 'logger/csv': ConfigKeyError raised while composing config: Key 'offlin' not in ...``)."""
    lines = str(error).strip().splitlines()
    return f"{lines[0]} {lines[1].strip()}" if lines[0].endswith(":") and len(lines) > 1 else lines[0]


def _schema_message(error: OmegaConfBaseException, overrides: Sequence[str]) -> str | None:
    """OmegaConf's refusal of an override as one line: the override, what the schema allows, the
    recipe's value (``None``: no override set that key)."""
    refused = re.sub(r"(\[\d+\])+$", "", error.full_key)  # a list's element: the list
    parsed = OverridesParser.create().parse_overrides(list(overrides))
    override = next((o for o in parsed if f"{o.key_or_group}.".startswith(f"{refused}.")), None)
    if override is None:
        return None
    try:  # the config this override changes: where its key is missing, or its value is the recipe's
        base = _compose([o.input_line for o in parsed if o is not override])
    except HydraException:
        base = OmegaConf.create()
    parent_key, _, leaf = refused.rpartition(".")
    parent = OmegaConf.select(base, parent_key) if parent_key else base
    if isinstance(error, ValidationError) and isinstance(parent, DictConfig) and leaf in parent:
        return _type_message(override, base, parent, leaf)
    where = f"'{parent_key}'" if parent_key else "the top level"
    known = ", ".join(sorted(str(k) for k in parent)) if isinstance(parent, DictConfig) else "none"
    return f"unknown config key '{override.key_or_group}'; the keys at {where} are: {known}"


def _type_message(override: Override, base: DictConfig, parent: DictConfig, leaf: str) -> str:
    key, value = override.key_or_group, override.value()
    default = OmegaConf.select(base, key, throw_on_resolution_failure=False)
    if isinstance(default, DictConfig | ListConfig):
        default = OmegaConf.to_container(default, resolve=True)
    expected = _expected_type(parent, leaf, default)
    refusal = "=null is not allowed" if value is None else f"={value!r} has type {_type_name(value)}"
    return f"{key}{refusal}; expected {expected} (the recipe's value is {default!r})"


def _expected_type(parent: DictConfig, leaf: str, default: Any) -> str:
    """The schema's type of ``parent.leaf`` (``float``, ``int or null``, ``list of int``)."""
    schema = OmegaConf.get_type(parent)
    hints = typing.get_type_hints(schema) if dataclasses.is_dataclass(schema) else {}
    return _hint_name(hints[leaf]) if leaf in hints else _type_name(default)


def _hint_name(hint: Any) -> str:
    args = [arg for arg in typing.get_args(hint) if arg is not type(None)]
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):  # Optional[int], int | None
        return " or ".join([*(_hint_name(arg) for arg in args), "null"])
    if origin is list:
        return f"list of {_hint_name(args[0])}"
    if origin is dict:
        return "mapping"
    return getattr(hint, "__name__", str(hint))


def _type_name(value: Any) -> str:
    if isinstance(value, list | ListConfig):
        return "list"
    if isinstance(value, dict | DictConfig):
        return "mapping"
    return type(value).__name__


def _check_group(group: str, choice: Any) -> None:
    options = group_options(group)
    if group == "recipe" and choice is None:
        return
    if not isinstance(choice, str) or choice not in options:
        extra = " or a model-based run directory (algo=ppo)" if group == "encoder" else ""
        raise ConfigError(f"{group}={choice} is not an option; choose one of {', '.join(options)}{extra}")


def encoder_run_overrides(overrides: Sequence[str]) -> list[str]:
    """``encoder=<run_dir>`` → ``encoder=checkpoint`` with that run's directory and history length."""
    rewritten = []
    for override in overrides:
        key, _, value = override.partition("=")
        if key != "encoder" or value in group_options("encoder") or "/" not in value:
            rewritten.append(override)
            continue
        run_dir = Path(value).expanduser().resolve()
        config_path = run_dir / ".hydra" / "config.yaml"
        if not config_path.is_file():
            raise ConfigError(f"encoder={value}: no {config_path}; give the directory of a model-based run")
        history_len = OmegaConf.load(config_path).encoder.history_len
        rewritten += [
            "encoder=checkpoint",
            f"encoder.run_dir={run_dir}",
            f"encoder.history_len={history_len}",
        ]
    return rewritten


def _group_choices(parsed: Sequence[Override]) -> list[Override]:
    """The overrides that pick a group's option (``env=...``), checked against its options."""
    return [o for o in parsed if o.key_or_group in GROUPS and o.package is None]


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:  # its parent package is missing
        return False


def _check_launcher(parsed: Sequence[Override]) -> None:
    for override in parsed:
        if override.key_or_group != "hydra/launcher":
            continue
        choice = override.value()
        if choice not in LAUNCHERS:
            raise ConfigError(
                f"hydra/launcher={choice} is not a launcher; choose one of {', '.join(LAUNCHERS)}"
            )
        module, extra = LAUNCHERS[choice]
        if module is not None and not _installed(module):
            raise ConfigError(
                f"hydra/launcher={choice} is not installed; pip install 'torchrl-domino[{extra}]'"
            )


def check_overrides(overrides: Sequence[str]) -> DictConfig:
    """Checks every override and returns the composed config; raises :class:`ConfigError`."""
    parsed = OverridesParser.create().parse_overrides(list(overrides))
    _check_launcher(parsed)
    for override in _group_choices(parsed):
        _check_group(override.key_or_group, override.value())
    cfg = compose_config(list(overrides))
    _check_read_groups(parsed, cfg)
    _check_confounded_env(cfg)
    _check_values(cfg)
    _check_shared_factors(cfg)
    return cfg


def check_seed(seed: Any) -> None:
    """Raises ``ValueError`` unless ``seed`` is an int >= 0: gymnasium refuses a negative seed, once the
    run directory exists."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed={seed!r} is not allowed; choose an integer >= 0")


# The values a constructor would refuse only once the run directory exists, refused before it does.
_VALUE_CHECKS: dict[str, Callable[[Any], object]] = {
    "seed": check_seed,
    "planner.compute_dtype": partial(check_compute_dtype, name="planner.compute_dtype"),
    "planner.optimizer": check_optimizer,
    "planner.noise_beta": check_noise_beta,
    "planner.keep_elite_frac": check_keep_elite_frac,
    "planner.population_decay": check_population_decay,
    "algo.compute_dtype": partial(check_compute_dtype, name="algo.compute_dtype"),
    "loss.cross_estimator": check_cross_estimator,
    "loss.cross_weight": check_cross_weight,
    "loss.negatives": check_negatives,
    "loss.positives": check_positives,
}


def _check_values(cfg: DictConfig) -> None:
    """A bad value of :data:`_VALUE_CHECKS` (the seed, the compute dtypes, the planner's optimiser and
    iCEM knobs, the loss's estimator, weight and negatives): one line before the run directory exists
    (nothing is measured here; ``auto`` is resolved when the run builds its parts)."""
    for name, check in _VALUE_CHECKS.items():
        value = OmegaConf.select(cfg, name, default=None)
        if value is None:
            continue  # unset (compute_dtype's float32), or a loss node without it (PEARL's)
        try:
            check(value)
        except ValueError as error:
            raise ConfigError(f"{name}: {error}" if name.startswith("loss.") else str(error)) from None


def _check_shared_factors(cfg: DictConfig) -> None:
    """``positives=shared_factor`` (``loss=domino_factored``) on an env whose train settings cannot give a
    head its confounder: one line naming the env, before the run directory exists."""
    from torchrl_domino.objectives.presets import get_preset

    loss = cfg.get("loss")
    if not isinstance(loss, DictConfig) or "preset" not in loss:
        return
    try:
        positives = loss.get("positives") or get_preset(loss.preset).positives
    except ValueError:
        return  # an unknown preset: the build reports it
    if positives != "shared_factor":
        return
    env_id = OmegaConf.select(cfg, "env.env_id")
    try:
        check_shared_factor_space(env_info(env_id).confounder_space.train)
    except ValueError as error:
        raise ConfigError(f"env {env_id}: {error}") from None


# the root groups a trainer may leave unread (env, algo and the rest are read by every one)
_OPTIONAL_GROUPS = ("encoder", "dynamics", "loss", "planner", "pretrain")


def _check_read_groups(parsed: Sequence[Override], cfg: DictConfig) -> None:
    """An override of a group the run's trainer never reads (``planner.horizon=10`` for PPO, ``loss=mino``
    for PEARL) would change nothing: one line naming it, before the run directory exists."""
    trainer = _trainer_class(cfg)
    if trainer is None:
        return
    for override in parsed:
        group = str(override.key_or_group).lstrip("+~").split(".")[0].split("@")[0]
        if group in _OPTIONAL_GROUPS and group not in trainer.config_groups:
            raise ConfigError(
                f"{override.input_line}: a {trainer.kind} run ({trainer.__name__}) does not read the {group} "
                f"group; drop it (it reads {', '.join(trainer.config_groups)})"
            )


def _trainer_class(cfg: DictConfig) -> type | None:
    """The trainer class ``algo._target_`` names, or ``None`` where it names none (the entry point reports
    that)."""
    from torchrl_domino.training.trainer import Trainer

    try:
        target = get_class(str(OmegaConf.select(cfg, "algo._target_")))
    except Exception:
        return None
    return target if isinstance(target, type) and issubclass(target, Trainer) else None


def _is_model_based(cfg: DictConfig) -> bool:
    from torchrl_domino.training.model_based.trainer import ModelBasedTrainer

    trainer = _trainer_class(cfg)
    return trainer is not None and issubclass(trainer, ModelBasedTrainer)


def _check_confounded_env(cfg: DictConfig) -> None:
    """env=mujoco: a one-line error, before the run directory exists, for a bad ``env.gym_id``,
    ``env.train`` or ``env.test`` (rather than OmegaConf's multi-line one when the run resolves
    ``env.env_id``), and for a model-based recipe, whose planner needs a ``reward_fn`` such an env lacks."""
    env = cfg.get("env")
    if not isinstance(env, DictConfig) or "gym_id" not in env:
        return
    try:
        env_id = confounded_env_id(env.gym_id, env.get("train"), env.get("test"))
        if _is_model_based(cfg):
            require_reward_fn(env_info(env_id))
    except ValueError as error:
        raise ConfigError(str(error)) from None


def sweep_values(override: Override) -> list[str]:
    """The override lines one sweep override stands for: ``seed=0,1`` → ``[seed=0, seed=1]``."""
    if not override.is_sweep_override():
        return [override.input_line]
    # get_key_element keeps the key's prefix (+, ++) and package (@...)
    return [f"{override.get_key_element()}={value}" for value in override.sweep_string_iterator()]


def check_sweep(overrides: Sequence[str]) -> int:
    """Checks a multirun's overrides (``recipe=mb_domino,mb_mino seed=0,1,2 ...``); returns its run count.

    Every combination of the swept groups is composed with every value of every other override (the
    i-th values together, one composition each), so a bad value anywhere in the grid stops the sweep
    before any run starts. Raises :class:`ConfigError`.
    """
    parsed = OverridesParser.create().parse_overrides(list(overrides))
    if any(override.key_or_group == "resume" for override in parsed):
        raise ConfigError("resume= continues one run; rerun a sweep's own command to resume the sweep")
    _check_launcher(parsed)
    groups = _group_choices(parsed)
    for override in groups:
        for line in sweep_values(override):
            _check_group(override.key_or_group, line.split("=", 1)[1])
    others = [sweep_values(o) for o in parsed if o not in groups]
    rounds = max((len(values) for values in others), default=1)
    for combination in itertools.product(*(sweep_values(o) for o in groups)):
        for i in range(rounds):
            values = [lines[min(i, len(lines) - 1)] for lines in others]
            cfg = compose_config([*combination, *values])
            _check_confounded_env(cfg)
            _check_values(cfg)
    return math.prod(len(sweep_values(o)) for o in parsed)
