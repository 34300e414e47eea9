"""Run summaries: a finished run's ``results.json`` (or its committed copy, ``seed<k>.json``) read into a
:class:`RunSummary` that knows its place in a grid (algo, budget, env, method, variant, seed) from the
choices and overrides it records, not from where the file lies. ``python -m torchrl_domino.reporting.report``
tables them; :mod:`torchrl_domino.reporting.sweep` finds which runs of a grid have finished."""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from torchrl_domino.training.config.groups import GROUPS
from torchrl_domino.utils.machine import machine_label

# The paper's names of the methods, in the order rows are listed.
LABELS = {
    "oracle": "oracle (true confounders)",
    "domino": "DOMINO",
    "domino_factored": "DOMINO, factor-sharing positives",
    "mino": "MINO",
    "tmcl": "T-MCL",
    "cadm": "CaDM",
    "ria": "RIA",
    "pearl": "PEARL",
    "none": "no context",
}
# A recipe's suffix for its method without adaptive planning (recipe/mb_<method>_noadapt.yaml).
NO_ADAPT = "_noadapt"
ENV_ORDER = (
    "pendulum_m_l",
    "cartpole_swingup_f_l",
    "halfcheetah_m_d",
    "crippled_halfcheetah_m_d",
    "ant_m_d",
    "crippled_ant_m_d",
    "hopper_m_d",
    "slim_humanoid_m_d",
)
# Overrides that say which cell of the grid a run is, or how it reports: not a variant of the method.
GRID_KEYS = ("recipe", "env", "budget", "seed", "logger", "progress", "overwrite", "resume")
# The machine of a summary written before results.json recorded one.
UNRECORDED_MACHINE = "unrecorded"
DEFAULT_CHOICES = {"env": "pendulum_m_l", "budget": "paper", "loss": "domino", "algo": "mb", "encoder": "set"}


@dataclass(frozen=True)
class RunSummary:
    """One finished run: where it sits in the grid, and its evaluation history."""

    path: Path
    algo: str
    budget: str
    env: str
    method: str
    variant: tuple[str, ...]
    seed: int
    seconds: float
    history: tuple[dict, ...]
    machine: str = UNRECORDED_MACHINE  # machine_label of the summary's "machine" (older summaries: none)

    @property
    def cell(self) -> tuple:
        """Where the run sits in a grid: the same cell is the same run, wherever its file lies."""
        return (self.algo, self.budget, self.env, self.method, self.variant, self.seed)

    @property
    def label(self) -> str:
        """The paper's name of the method (``PPO+DOMINO``, ``T-MCL``), with its variant overrides."""
        base = self.method.removesuffix(NO_ADAPT)
        name = LABELS.get(base, base)
        if self.method.endswith(NO_ADAPT):
            name = f"{name} w/o adaptive planning"
        if self.algo == "ppo":
            name = "plain PPO" if self.method == "none" else f"PPO+{name}"
        return f"{name} [{' '.join(self.variant)}]" if self.variant else name


def _choices(summary: dict) -> dict[str, Any]:
    """The run's group choices: recorded by the run, else read from its overrides (older summaries)."""
    choices = dict(DEFAULT_CHOICES)
    if "choices" in summary:
        choices.update({k: v for k, v in summary["choices"].items() if v is not None})
        return choices
    for override in summary.get("overrides", []):
        key, _, value = override.partition("=")
        if key in GROUPS:
            choices[key] = value
    if "recipe" in choices:
        choices["algo"] = choices["recipe"].split("_", 1)[0]
    return choices


def _method(choices: dict[str, Any], algo: str) -> str:
    if choices.get("recipe"):
        return choices["recipe"].split("_", 1)[-1]  # mb_domino -> domino; pearl -> pearl
    if algo == "ppo" and choices.get("encoder") == "none":
        return "none"
    return choices["loss"]


def read_summary(path: Path) -> RunSummary | None:
    """The run summary in ``path``, or ``None`` when the file is not one (no evaluation history)."""
    try:
        summary = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if not isinstance(summary, dict) or not summary.get("history") or "algo" not in summary:
        return None
    choices = _choices(summary)
    overrides = summary.get("overrides", [])
    seed = summary.get("seed")
    if seed is None:
        seeds = [o.split("=", 1)[1] for o in overrides if o.startswith("seed=")]
        seed = int(seeds[-1]) if seeds else 0
    variant = tuple(sorted(o for o in overrides if o.split("=", 1)[0].lstrip("+~") not in GRID_KEYS))
    return RunSummary(
        path=path,
        algo=summary["algo"],
        budget=choices["budget"],
        env=choices["env"],
        method=_method(choices, summary["algo"]),
        variant=variant,
        seed=int(seed),
        seconds=float(summary.get("seconds", float("nan"))),
        history=tuple(summary["history"]),
        machine=machine_label(summary["machine"]) if summary.get("machine") else UNRECORDED_MACHINE,
    )


def find_runs(directories: Iterable[Path]) -> list[RunSummary]:
    """Every run summary under ``directories`` (``results.json`` and ``seed*.json``), each run once."""
    runs, seen = [], set()
    for directory in directories:
        if not directory.is_dir():
            raise FileNotFoundError(f"{directory} is not a directory; give a multirun directory or results/")
        for path in sorted([*directory.rglob("results.json"), *directory.rglob("seed*.json")]):
            summary = read_summary(path)
            if summary is not None and summary.cell not in seen:  # a run committed and in its run dir
                seen.add(summary.cell)
                runs.append(summary)
    return runs
