"""Command-line overrides, checked before Hydra runs anything: one-line errors naming the bad value.

Hydra's own messages for a wrong option or key span several lines and arrive after the run directory
exists; these checks compose the config first (Hydra's compose API, no side effects) and name the value
and what is allowed. Types are checked against the recipe's own value: an override must keep the type
of the value it replaces (an int may replace a float; anything may replace ``null``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException
from omegaconf import DictConfig, ListConfig, OmegaConf

from torchrl_domino.training.envs import registered_episode_len
from torchrl_domino.training.ppo import paper_ppo_frames

RECIPES_DIR = Path(__file__).resolve().parent.parent / "recipes"
CONFIG_NAME = "config"
GROUPS = (
    "env",
    "encoder",
    "dynamics",
    "loss",
    "planner",
    "algo",
    "logger",
    "budget",
    "algo_budget",
    "recipe",
)
RUN_KEYS_WITHOUT_DEFAULT_TYPE = ("resume",)


# Recipes read the paper's PPO budget (algo_budget/ppo_paper.yaml) and the registered episode length
# (algo/ppo.yaml) per env through these resolvers.
OmegaConf.register_new_resolver("domino_paper_ppo_frames", paper_ppo_frames, replace=True)
OmegaConf.register_new_resolver("domino_registered_episode_len", registered_episode_len, replace=True)


class ConfigError(ValueError):
    """A bad override: unknown option or key, or a value of the wrong type."""


def group_options(group: str) -> list[str]:
    """The options of a config group: the YAML files in ``recipes/<group>/``."""
    return sorted(path.stem for path in (RECIPES_DIR / group).glob("*.yaml"))


def compose_config(overrides: Sequence[str] = ()) -> DictConfig:
    """The config these overrides give, composed without running anything; Hydra errors become a
    one-line :class:`ConfigError`."""
    initialized = GlobalHydra.instance().is_initialized()
    if initialized:  # e.g. called from inside a running Hydra app
        GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(RECIPES_DIR), version_base="1.3"):
            return compose(config_name=CONFIG_NAME, overrides=list(overrides))
    except HydraException as error:
        first = str(error).strip().splitlines()[0]
        raise ConfigError(first) from error


def _type_name(value: Any) -> str:
    if isinstance(value, (list, ListConfig)):
        return "list"
    if isinstance(value, (dict, DictConfig)):
        return "mapping"
    return type(value).__name__


def _same_kind(default: Any, value: Any) -> bool:
    if default is None or value is None:
        return True
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, float):
        return isinstance(value, (int, float))
    if isinstance(default, int):
        return isinstance(value, int)
    if isinstance(default, str):
        return isinstance(value, str)
    return _type_name(default) == _type_name(value)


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


def _check_key(base: DictConfig, key: str, value: Any) -> None:
    parent_key, _, leaf = key.rpartition(".")
    parent = OmegaConf.select(base, parent_key) if parent_key else base
    if not isinstance(parent, DictConfig) or leaf not in list(parent.keys()):  # `in` skips ??? values
        where = f"'{parent_key}'" if parent_key else "the top level"
        known = ", ".join(sorted(str(k) for k in parent)) if isinstance(parent, DictConfig) else "none"
        raise ConfigError(f"unknown config key '{key}'; the keys at {where} are: {known}")
    if key in RUN_KEYS_WITHOUT_DEFAULT_TYPE:
        return
    try:
        default = OmegaConf.select(base, key, throw_on_missing=False)
    except Exception:  # an interpolation only a running Hydra app resolves (hydra:...): no type to check
        return
    if isinstance(default, (DictConfig, ListConfig)):
        default = OmegaConf.to_container(default, resolve=True)
    if not _same_kind(default, value):
        raise ConfigError(
            f"{key}={value!r} has type {_type_name(value)}; expected {_type_name(default)} "
            f"(the recipe's value is {default!r})"
        )


def check_overrides(overrides: Sequence[str]) -> DictConfig:
    """Checks every override and returns the composed config; raises :class:`ConfigError`."""
    parsed = OverridesParser.create().parse_overrides(list(overrides))
    group_overrides = []
    for override in parsed:
        key = override.key_or_group
        if key in GROUPS and override.package is None:
            _check_group(key, override.value())
            group_overrides.append(override.input_line)
    base = compose_config(group_overrides)
    for override in parsed:
        key = override.key_or_group
        if key in GROUPS or key.startswith("hydra.") or key.startswith("hydra/"):
            continue
        if override.is_add() or override.is_force_add() or override.is_delete():
            continue  # the user asked for a new key (+key) or a removal (~key) explicitly
        _check_key(base, key, override.value())
    return compose_config(list(overrides))
