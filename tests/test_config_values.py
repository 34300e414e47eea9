"""Every numeric value of every algorithm's config, set out of range: a one-line error naming it, before
any training step, with no run directory left behind (issue 49's sweep over the config's values)."""

from __future__ import annotations

import sys

import pytest
from omegaconf import DictConfig

from torchrl_domino.train import main
from torchrl_domino.training.config.checks import compose_config
from torchrl_domino.training.trainer import Trainer

SMOKE = ["budget=smoke", "logger=none", "progress=false"]
# The groups swept per algorithm. PPO's env, encoder, dynamics and loss are built by the same
# functions as the model-based ones, so its algo group is the new ground; PEARL reads only env and algo
# (PPO plans nothing and PEARL infers its own context: an override of a group they do not read is
# refused, test_an_override_of_a_group_the_trainer_does_not_read_is_refused).
READS = {
    "mb_domino": ("env", "encoder", "dynamics", "loss", "planner", "algo"),
    "ppo_domino": ("algo",),
    "pearl": ("algo",),
}
# values for which -1 is in range: none today; a new one goes here with the reason
NEGATIVE_ALLOWED: set[str] = set()


def numeric_leaves(node: DictConfig, prefix: str = "") -> list[str]:
    """Dotted names of the int and float values under ``node`` (not bools, not ``_target_``-style keys)."""
    names = []
    for key in node:
        if str(key).startswith("_"):
            continue
        value = node[key]
        if isinstance(value, DictConfig):
            names += numeric_leaves(value, f"{prefix}{key}.")
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            names.append(f"{prefix}{key}")
    return names


def cases() -> list[tuple[str, str]]:
    out = []
    for recipe, groups in READS.items():
        cfg = compose_config([f"recipe={recipe}", *SMOKE])
        out += [(recipe, "seed")]
        for group in groups:
            out += [
                (recipe, f"{group}.{name}")
                for name in numeric_leaves(cfg[group])
                if f"{group}.{name}" not in NEGATIVE_ALLOWED
            ]
    return out


def test_the_sweep_covers_every_algorithm_and_the_values_that_were_refused_late():
    names = {name for _, name in cases()}
    for late in ("loss.trajectory_temperature", "planner.init_var", "algo.prediction_horizon", "algo.lmbda"):
        assert late in names
    assert {recipe for recipe, _ in cases()} == set(READS)


@pytest.mark.parametrize(("recipe", "name"), cases())
def test_a_negative_value_is_a_one_line_error_with_nothing_left(recipe, name, tmp_path, monkeypatch):
    def no_training(self):
        raise AssertionError(f"{name}=-1 was accepted: the run reached its training loop")

    monkeypatch.setattr(sys, "argv", ["domino-train"])
    for trainer_class in Trainer.__subclasses__():
        monkeypatch.setattr(trainer_class, "train", no_training)
    run_dir = tmp_path / "run"
    with pytest.raises(SystemExit) as error:
        main([f"recipe={recipe}", *SMOKE, f"{name}=-1", f"hydra.run.dir={run_dir}"])
    message = str(error.value.code)
    assert message.startswith("error: ") and "\n" not in message, message
    assert f"{name.rsplit('.', 1)[-1]}=-1" in message, message  # it names the value
    assert not run_dir.exists()


@pytest.mark.parametrize(
    ("recipe", "override"),
    [("ppo_domino", "planner.horizon=10"), ("ppo_none", "planner=icem"), ("pearl", "loss=mino"),
     ("pearl", "encoder.history_len=20"), ("pearl", "dynamics.hidden_size=8")],
)  # fmt: skip
def test_an_override_of_a_group_the_trainer_does_not_read_is_refused(recipe, override, tmp_path):
    run_dir = tmp_path / "run"
    with pytest.raises(SystemExit) as error:
        main([f"recipe={recipe}", *SMOKE, override, f"hydra.run.dir={run_dir}"])
    message = str(error.value.code)
    group = override.split("=")[0].split(".")[0]
    assert message.startswith(f"error: {override}: ") and f"does not read the {group} group" in message
    assert "\n" not in message and not run_dir.exists()
