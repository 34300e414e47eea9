"""Where the recipes are and which config groups they have: plain data, no Hydra or trainer imports
(a run summary's reader, :mod:`torchrl_domino.reporting.run_summaries`, needs only :data:`GROUPS`)."""

from __future__ import annotations

from pathlib import Path

RECIPES_DIR = Path(__file__).resolve().parents[2] / "recipes"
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
