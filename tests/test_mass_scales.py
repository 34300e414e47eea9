"""``mass_scales``: what the MuJoCo envs' ``mass`` confounder scales (``mujoco_confounded.py``).

``"mass_and_inertia"`` (the default) scales ``body_mass`` and ``body_inertia``; ``"body_mass"`` scales
``body_mass`` only, as the official DOMINO code's ``half_cheetah_env.py`` does. The option reaches the
env through ``gymnasium.make`` kwargs, ``make_confounded`` and the recipes' ``env.mass_scales``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hydra.utils import instantiate

import domino_envs
from torchrl_domino.training.config.checks import compose_config
from torchrl_domino.training.envs import DominoEnvFactory

HALF_CHEETAH = "domino_envs/HalfCheetah-m-d-v0"
PENDULUM = "domino_envs/Pendulum-m-l-v0"
CARTPOLE = "domino_envs/CartPoleSwingUp-f-l-v0"
MUJOCO_IDS = (
    HALF_CHEETAH,
    "domino_envs/Ant-m-d-v0",
    "domino_envs/SlimHumanoid-m-d-v0",
    "domino_envs/Hopper-m-d-v0",
    "domino_envs/CrippledAnt-m-d-v0",
    "domino_envs/CrippledHalfCheetah-m-d-v0",
)
SETTING = {"mass": 1.5, "damping": 1.0}
BAD_VALUE_MESSAGE = (
    "mass_scales='inertia' is not one of 'mass_and_inertia', 'body_mass': 'mass_and_inertia' scales "
    "body_mass and body_inertia, 'body_mass' body_mass only"
)


def nominal_model(env_id: str):
    """A fresh env's model, before any setting is applied: the XML's masses and inertias."""
    return gym.make(env_id).unwrapped.model


def reset_at(env: gym.Env, setting: dict[str, float]):
    env.reset(seed=0, options={"confounders": setting})
    return env.unwrapped.model


@pytest.mark.parametrize("env_id", MUJOCO_IDS)
def test_body_mass_scales_the_masses_and_leaves_the_inertia_nominal(env_id):
    nominal = nominal_model(env_id)
    env = gym.make(env_id, mass_scales="body_mass")
    assert env.unwrapped.mass_scales == "body_mass"
    model = reset_at(env, SETTING)
    np.testing.assert_allclose(model.body_mass, 1.5 * nominal.body_mass, rtol=1e-12)
    np.testing.assert_array_equal(model.body_inertia, nominal.body_inertia)
    # mj_setConst still ran: the derived subtree masses follow the new masses.
    np.testing.assert_allclose(model.body_subtreemass, 1.5 * nominal.body_subtreemass, rtol=1e-12)
    # Back to nominal, from the stored arrays.
    model = reset_at(env, {"mass": 1.0, "damping": 1.0})
    np.testing.assert_array_equal(model.body_mass, nominal.body_mass)
    np.testing.assert_array_equal(model.body_inertia, nominal.body_inertia)


@pytest.mark.parametrize("kwargs", [{}, {"mass_scales": "mass_and_inertia"}], ids=["default", "explicit"])
def test_mass_and_inertia_scales_both(kwargs):
    nominal = nominal_model(HALF_CHEETAH)
    env = gym.make(HALF_CHEETAH, **kwargs)
    assert env.unwrapped.mass_scales == "mass_and_inertia"
    model = reset_at(env, SETTING)
    np.testing.assert_allclose(model.body_mass, 1.5 * nominal.body_mass, rtol=1e-12)
    np.testing.assert_allclose(model.body_inertia, 1.5 * nominal.body_inertia, rtol=1e-12)
    assert np.any(nominal.body_inertia > 0)  # so the scaled inertia differs from the nominal one


def test_the_two_rules_give_different_dynamics():
    """The same actions from the same state part ways: the inertia matters to the rollout."""
    observations = []
    for mass_scales in ("mass_and_inertia", "body_mass"):
        env = gym.make(HALF_CHEETAH, mass_scales=mass_scales)
        env.reset(seed=0, options={"confounders": SETTING})
        env.action_space.seed(0)
        for _ in range(20):
            obs, *_ = env.step(env.action_space.sample())
        observations.append(obs)
    assert not np.allclose(*observations)


@pytest.mark.parametrize("value", ["inertia", "Body_Mass"])
def test_a_bad_value_is_refused_at_construction_in_one_line(value):
    with pytest.raises(ValueError) as error:
        gym.make(HALF_CHEETAH, mass_scales=value)
    message = str(error.value)
    assert message == BAD_VALUE_MESSAGE.replace("'inertia'", repr(value), 1)
    assert "\n" not in message


def test_a_bad_value_is_refused_before_the_model_is_built(monkeypatch):
    from domino_envs.mujoco_confounded import MujocoScaling

    def fail(self):
        raise AssertionError("the model was built before the check")

    monkeypatch.setattr(MujocoScaling, "_initialize_simulation", fail)
    with pytest.raises(ValueError, match="mass_scales=None is not one of"):
        gym.make(HALF_CHEETAH, mass_scales=None)


def test_make_confounded_takes_the_option_and_register_confounded_checks_it():
    nominal = domino_envs.make_confounded("Walker2d-v5").unwrapped.model
    env = domino_envs.make_confounded("Walker2d-v5", mass_scales="body_mass")
    model = reset_at(env, SETTING)
    np.testing.assert_allclose(model.body_mass, 1.5 * nominal.body_mass, rtol=1e-12)
    np.testing.assert_array_equal(model.body_inertia, nominal.body_inertia)
    with pytest.raises(ValueError, match=r"^mass_scales='inertia' is not one of"):
        domino_envs.register_confounded(
            "domino_envs/Walker2dBadMass-v0", "Walker2d-v5", mass_scales="inertia"
        )
    assert "domino_envs/Walker2dBadMass-v0" not in gym.registry


def test_only_the_mujoco_envs_are_mujoco():
    assert [domino_envs.is_mujoco_env(env_id) for env_id in (PENDULUM, CARTPOLE)] == [False, False]
    assert all(domino_envs.is_mujoco_env(env_id) for env_id in MUJOCO_IDS)
    assert domino_envs.is_mujoco_env(domino_envs.register_confounded(None, "Walker2d-v5"))


# -- the TorchRL factory --------------------------------------------------------------------------
def copies(env) -> list:
    """The unwrapped gymnasium envs of a factory's vector env."""
    return [copy.unwrapped for copy in env.base_env._env.envs]


def test_the_factory_passes_the_option_to_every_env_it_makes():
    factory = DominoEnvFactory(
        HALF_CHEETAH, episode_len=5, history_len=2, num_envs=2, mass_scales="body_mass"
    )
    nominal = nominal_model(HALF_CHEETAH)
    evaluation = factory.evaluation_env([SETTING, {"mass": 0.5, "damping": 1.0}])
    evaluation.reset()
    for copy, mass in zip(copies(evaluation), (1.5, 0.5), strict=True):
        assert copy.confounders["mass"] == mass
        np.testing.assert_allclose(copy.model.body_mass, mass * nominal.body_mass, rtol=1e-12)
        np.testing.assert_array_equal(copy.model.body_inertia, nominal.body_inertia)
    envs = [evaluation, factory.collection_env(), factory.planning_env(3)]
    assert [[copy.mass_scales for copy in copies(env)] for env in envs] == [
        ["body_mass"] * n for n in (2, 2, 3)
    ]
    for env in envs:
        env.close()


def test_the_factory_default_scales_both():
    factory = DominoEnvFactory(HALF_CHEETAH, episode_len=5, history_len=2)
    assert factory.mass_scales == "mass_and_inertia" and factory.gym_kwargs() == {}
    env = factory.evaluation_env([SETTING])
    env.reset()
    (copy,) = copies(env)
    nominal = nominal_model(HALF_CHEETAH)
    np.testing.assert_allclose(copy.model.body_inertia, 1.5 * nominal.body_inertia, rtol=1e-12)
    env.close()


def test_the_recipe_key_reaches_the_factory():
    assert compose_config(["env=pendulum_m_l"]).env.mass_scales == "mass_and_inertia"
    cfg = compose_config(["env=halfcheetah_m_d", "env.mass_scales=body_mass"])
    factory = instantiate(cfg.env)
    assert isinstance(factory, DominoEnvFactory) and factory.mass_scales == "body_mass"
    assert factory.gym_kwargs() == {"mass_scales": "body_mass"}


@pytest.mark.parametrize("env_id", [PENDULUM, CARTPOLE])
def test_the_factory_refuses_body_mass_for_an_env_that_is_not_mujoco(env_id):
    assert DominoEnvFactory(env_id, mass_scales="mass_and_inertia").gym_kwargs() == {}
    with pytest.raises(ValueError) as error:
        DominoEnvFactory(env_id, mass_scales="body_mass")
    assert str(error.value) == (
        f"env.mass_scales='body_mass' is for the MuJoCo envs (it picks whether mass scales body_inertia "
        f"too), and {env_id} is not one; leave it at 'mass_and_inertia'"
    )


def test_the_factory_refuses_a_bad_value_in_one_line():
    with pytest.raises(ValueError) as error:
        DominoEnvFactory(HALF_CHEETAH, mass_scales="inertia")
    assert str(error.value) == f"env.{BAD_VALUE_MESSAGE}"
