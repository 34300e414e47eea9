"""The recipes' structured-config schemas: OmegaConf's checks at compose time, as one-line errors."""

import dataclasses

import pytest
from omegaconf import OmegaConf

from torchrl_domino.training.config.checks import ConfigError, compose_config, group_options

TYPED_GROUPS = ("env", "encoder", "dynamics", "loss", "planner", "algo", "logger")


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["algo.lr=abc"], "algo.lr='abc' has type str; expected float (the recipe's value is 0.0001)"),
        (
            ["recipe=ppo_domino", "pretrain.num_negatives=many"],
            "pretrain.num_negatives='many' has type str; expected int (the recipe's value is 15)",
        ),
        (
            ["recipe=ppo_domino", "algo.hidden_sizes=[64,wide]"],
            "algo.hidden_sizes=[64, 'wide'] has type list; expected list of int "
            "(the recipe's value is [64, 64])",
        ),
        (["algo.epochs=null"], "algo.epochs=null is not allowed; expected int (the recipe's value is 50)"),
        (
            ["planner.num_particles=2.5"],
            "planner.num_particles=2.5 has type float; expected int or null (the recipe's value is None)",
        ),
    ],
)
def test_a_wrong_type_in_a_nested_key_is_one_line_naming_the_schemas_type(overrides, message):
    with pytest.raises(ConfigError) as error:
        compose_config(overrides)
    assert str(error.value) == message


def test_a_key_of_another_option_is_unknown_in_this_one():
    assert compose_config(["encoder=set", "encoder.pooling=attention"]).encoder.pooling == "attention"
    with pytest.raises(ConfigError) as error:
        compose_config(["encoder=mlp", "encoder.pooling=attention"])
    assert str(error.value) == (
        "unknown config key 'encoder.pooling'; the keys at 'encoder' are: "
        "_partial_, _target_, architecture, context_dim, hidden_sizes, history_len"
    )


def test_an_int_passes_for_a_float_and_null_where_the_schema_says_optional():
    cfg = compose_config(["algo.lr=1", "algo.eval_train_settings=null", "planner.compute_dtype=null"])
    assert cfg.algo.lr == 1.0 and isinstance(cfg.algo.lr, float)
    assert cfg.algo.eval_train_settings is None and cfg.planner.compute_dtype is None


def test_interpolations_resolve_to_the_schemas_type():
    cfg = compose_config(["recipe=ppo_domino", "env=hopper_m_d"])
    assert cfg.algo.total_frames == 5_000_000 and cfg.env.episode_len == 500  # through the resolvers
    assert cfg.env.history_len == cfg.encoder.history_len == 10  # ${encoder.history_len}


@pytest.mark.parametrize("group", TYPED_GROUPS)
def test_every_option_of_every_group_has_a_schema(group):
    """A YAML without a schema in its defaults list would compose unchecked."""
    for option in group_options(group):
        cfg = compose_config([f"{group}={option}"])
        assert dataclasses.is_dataclass(OmegaConf.get_type(cfg[group])), f"{group}={option}"
