"""``domino_envs.make_confounded`` / ``register_confounded``: any gymnasium MuJoCo env, confounded.

Tested on two envs that are not among the eight (Walker2d-v5, InvertedDoublePendulum-v5; both have
non-zero joint damping, so the damping rule is visible). The expected arrays are gymnasium's own nominal
model times the factors, and the rule of one of the eight (HalfCheetah-m-d) on the same factors.
"""

from __future__ import annotations

import sys

import gymnasium as gym
import numpy as np
import pytest
import torch

import domino_envs
from domino_envs import make_confounded, register_confounded
from domino_envs.confounders import MUJOCO_TEST, MUJOCO_TRAIN
from torchrl_domino.planners import ContextCEMPlanner
from torchrl_domino.train import build_trainer, main
from torchrl_domino.training import DominoEnvFactory, make_env
from torchrl_domino.training.config.checks import compose_config

ENVS = ("Walker2d-v5", "InvertedDoublePendulum-v5")
HALF_CHEETAH = "domino_envs/HalfCheetah-m-d-v0"
SCALED = ("body_mass", "body_inertia", "dof_damping")
# Derived by mj_setConst from the masses: they must follow the scaled model.
DERIVED = ("body_subtreemass", "dof_invweight0", "body_invweight0", "actuator_acc0")


def nominal_model(env_id: str):
    """gymnasium's own, unconfounded model."""
    return gym.make(env_id).unwrapped.model


def one_line_error(call) -> str:
    with pytest.raises(ValueError) as error:
        call()
    message = str(error.value)
    assert "\n" not in message, message
    return message


@pytest.fixture
def registered():
    """Ids a test registers with register_confounded, removed from gymnasium's registry afterwards."""
    ids: list[str] = []
    yield ids
    for env_id in ids:
        if domino_envs.any_mujoco.is_registered_confounded(env_id):
            del gym.registry[env_id]


# -- the physics -------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ENVS)
def test_mass_inertia_and_damping_scale_from_nominal_and_never_compound(env_id):
    nominal = nominal_model(env_id)
    env = make_confounded(env_id)
    model = env.unwrapped.model
    env.unwrapped.set_confounders({"mass": 2.0, "damping": 0.5})
    for seed in range(3):
        env.reset(seed=seed)
    np.testing.assert_allclose(model.body_mass, nominal.body_mass * 2.0, rtol=1e-12)
    np.testing.assert_allclose(model.body_inertia, nominal.body_inertia * 2.0, rtol=1e-12)
    np.testing.assert_allclose(model.dof_damping, nominal.dof_damping * 0.5, rtol=1e-12)
    np.testing.assert_allclose(model.body_subtreemass, nominal.body_subtreemass * 2.0, rtol=1e-12)
    assert np.abs(model.dof_damping).max() > 0  # the damping rule is visible on these envs
    env.reset(seed=3, options={"confounders": {"mass": 1.5}})  # from nominal, not from 2.0
    np.testing.assert_allclose(model.body_mass, nominal.body_mass * 1.5, rtol=1e-12)
    np.testing.assert_allclose(model.body_inertia, nominal.body_inertia * 1.5, rtol=1e-12)
    np.testing.assert_allclose(model.dof_damping, nominal.dof_damping * 0.5, rtol=1e-12)
    env.reset(seed=4, options={"confounders": {"mass": 1.0, "damping": 1.0}})
    for name in SCALED:
        np.testing.assert_array_equal(getattr(model, name), getattr(nominal, name))
    np.testing.assert_allclose(model.body_subtreemass, nominal.body_subtreemass, rtol=1e-12)


def test_the_rule_is_the_eight_envs_rule():
    """HalfCheetah-v5 through make_confounded against domino_envs/HalfCheetah-m-d-v0 (one model file):
    the same factors give the same model arrays, derived constants and next state."""
    generic, ours = make_confounded("HalfCheetah-v5"), gym.make(HALF_CHEETAH)
    action = np.linspace(-1, 1, 6)
    for setting in (
        {"mass": 1.6, "damping": 0.4},
        {"mass": 0.75, "damping": 1.25},
        {"mass": 1.0, "damping": 1.0},
    ):
        obs_g, _ = generic.reset(seed=0, options={"confounders": setting})
        obs_o, _ = ours.reset(seed=0, options={"confounders": setting})
        for name in SCALED + DERIVED:
            np.testing.assert_array_equal(
                getattr(generic.unwrapped.model, name), getattr(ours.unwrapped.model, name), err_msg=name
            )
        np.testing.assert_array_equal(obs_g, obs_o)
        np.testing.assert_array_equal(generic.step(action)[0], ours.step(action)[0])


@pytest.mark.parametrize("env_id", ENVS)
def test_the_nominal_setting_is_gymnasiums_env_and_others_change_the_dynamics(env_id):
    reference, env = gym.make(env_id), make_confounded(env_id)
    env.reset(seed=0, options={"confounders": {"mass": 1.6, "damping": 0.4}})  # leave nominal first
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (20, *env.action_space.shape))
    obs_r, _ = reference.reset(seed=1)
    obs_e, _ = env.reset(seed=1, options={"confounders": {"mass": 1.0, "damping": 1.0}})
    np.testing.assert_array_equal(obs_r, obs_e)
    for action in actions:  # gymnasium's own observation, reward and termination, step for step
        step_r, step_e = reference.step(action), env.step(action)
        np.testing.assert_array_equal(step_r[0], step_e[0])
        assert step_r[1:3] == step_e[1:3]
        if step_r[2]:
            break
    heavy, _ = env.reset(seed=1, options={"confounders": {"mass": 1.6, "damping": 0.4}})
    reference.reset(seed=1)
    nominal_next = reference.step(actions[0])[0]
    heavy_next, _, _, _, info = env.step(actions[0])
    np.testing.assert_array_equal(heavy, obs_r)  # the same start state ...
    assert np.abs(heavy_next - nominal_next).max() > 1e-6  # ... and other physics
    assert info["confounders"] == {"mass": 1.6, "damping": 0.4}


# -- the confounder API ------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ENVS)
def test_the_api_is_the_eight_envs_api(env_id):
    env, ours = make_confounded(env_id).unwrapped, gym.make(HALF_CHEETAH).unwrapped
    space = env.confounder_space
    assert space == ours.confounder_space  # names, docs, the paper's MuJoCo sets, nominal 1
    assert space.names == ("mass", "damping")
    assert space.train == {"mass": MUJOCO_TRAIN, "damping": MUJOCO_TRAIN}
    assert space.test == {"mass": MUJOCO_TEST, "damping": MUJOCO_TEST}
    assert len(space.settings("train")) == 25 and len(space.settings("test")) == 16
    assert env.confounders == {"mass": 1.0, "damping": 1.0}
    env.set_confounders({"mass": 1.5})
    env.set_confounders({"damping": 0.4})  # partial updates before a reset accumulate
    assert env.confounders == {"mass": 1.0, "damping": 1.0}  # pending until the reset
    env.reset(seed=0)
    assert env.confounders == {"mass": 1.5, "damping": 0.4}
    for bad in ({"friction": 1.0}, {"mass": -1.0}, {"damping": float("nan")}, {"mass": "1.5"}):
        assert one_line_error(lambda b=bad: env.set_confounders(b)) == one_line_error(
            lambda b=bad: ours.set_confounders(b)
        )
    assert env.confounders == {"mass": 1.5, "damping": 0.4}


def test_value_sets_are_the_callers_and_a_name_left_out_keeps_the_papers():
    env = make_confounded("Walker2d-v5", train={"mass": [0.5, 1.0]}, test={"damping": (2.0,)})
    space = env.unwrapped.confounder_space
    assert space.train == {"mass": (0.5, 1.0), "damping": MUJOCO_TRAIN}
    assert space.test == {"mass": MUJOCO_TEST, "damping": (2.0,)}
    assert [s["mass"] for s in space.settings("train")[::5]] == [0.5, 1.0]


def test_reward_fn_exists_only_when_given():
    env = make_confounded("InvertedDoublePendulum-v5")
    assert not hasattr(env.unwrapped, "reward_fn") and not hasattr(env.unwrapped, "done_fn")

    def alive(obs, action, next_obs):
        return next_obs[..., 0] * 0 + 1.0

    def never(next_obs):
        return next_obs[..., 0] < -np.inf

    given = make_confounded("InvertedDoublePendulum-v5", reward_fn=alive, done_fn=never).unwrapped
    assert given.reward_fn is alive and given.done_fn is never


def test_make_kwargs_reach_gymnasium():
    env = make_confounded("Walker2d-v5", max_episode_steps=7, terminate_when_unhealthy=False)
    assert env.spec.max_episode_steps == 7 and not env.unwrapped._terminate_when_unhealthy
    assert make_confounded("Walker2d-v5").spec.max_episode_steps == 1000  # gymnasium's


# -- registration ------------------------------------------------------------------------------------
def test_registration_works_through_gymnasium_make_and_our_factory(registered):
    env_id = register_confounded(None, "Walker2d-v5")
    assert env_id == "domino_envs/Walker2d-m-d-v5"
    assert domino_envs.check_env_id(env_id) == env_id
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == 1000
    assert env.unwrapped.confounder_space.names == ("mass", "damping")

    name = "domino_envs/TestLightWalker-v0"
    registered.append(name)
    assert register_confounded(name, "Walker2d-v5", train={"mass": (0.5,)}, max_episode_steps=30) == name
    spec = gym.spec(name)
    assert register_confounded(name, "Walker2d-v5", train={"mass": (0.5,)}, max_episode_steps=30) == name
    assert gym.spec(name) is spec  # the same arguments again: nothing to do
    env = gym.make(name)
    assert env.spec.max_episode_steps == 30 and env.unwrapped.confounder_space.train["mass"] == (0.5,)
    register_confounded(name, "Walker2d-v5", train={"mass": (0.6,)})  # other arguments: replaced
    assert gym.make(name).unwrapped.confounder_space.train["mass"] == (0.6,)

    factory = DominoEnvFactory(name, episode_len=5, history_len=3, num_envs=1)
    assert factory.info().confounder_space.train["mass"] == (0.6,) and factory.info().reward_fn is None
    torchrl_env = make_env(name, episode_len=5, history_len=3, settings={"mass": 0.6, "damping": 1.6})
    rollout = torchrl_env.rollout(5)
    assert rollout["confounders"][0].tolist() == pytest.approx([0.6, 1.6])
    assert rollout["history"].shape[-2] == 3


def test_the_factory_takes_a_gymnasium_id_and_value_sets():
    factory = DominoEnvFactory(gym_id="InvertedDoublePendulum-v5", train={"mass": [0.5, 2.0]}, episode_len=5)
    assert factory.env_id == "domino_envs/InvertedDoublePendulum-m-d-v5"
    assert factory.train == {"mass": (0.5, 2.0), "damping": MUJOCO_TRAIN}
    assert factory.info().confounder_space.train["mass"] == (0.5, 2.0)
    with pytest.raises(ValueError, match=r"^env\.train / env\.test are for env\.gym_id"):
        DominoEnvFactory(HALF_CHEETAH, train={"mass": [1.0]})


def test_the_config_group_takes_a_gymnasium_id():
    cfg = compose_config(["recipe=ppo_domino", "env=mujoco", "env.gym_id=InvertedDoublePendulum-v5"])
    assert cfg.env.env_id == "domino_envs/InvertedDoublePendulum-m-d-v5"  # the resolver registered it
    assert cfg.env.episode_len == 1000  # the registered length, as PPO runs every env
    assert cfg.algo.total_frames == 5_000_000  # the paper's MuJoCo budget
    cfg = compose_config(["recipe=ppo_oracle", "env=mujoco", "env.train.mass=[0.5,1.0]"])
    assert cfg.env.env_id == "domino_envs/Walker2d-m-d-v5" and cfg.encoder.env_id == cfg.env.env_id
    assert gym.spec(cfg.env.env_id).kwargs["train"]["mass"] == (0.5, 1.0)


# -- bad input ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "expected"),
    [
        ({"env_id": "CartPole-v1"}, "env id 'CartPole-v1' is not a MuJoCo env (its entry point is gymnasium"),
        ({"env_id": "Walker-v5"}, "env id 'Walker-v5' is not a gymnasium env (Environment `Walker` doesn't"),
        ({"env_id": "Walker2d-v3"}, "env id 'Walker2d-v3' is not a MuJoCo env"),
        ({"env_id": HALF_CHEETAH}, f"env id '{HALF_CHEETAH}' is already a domino env"),
        ({"env_id": 3}, "env id 3 is not a string; choose a gymnasium MuJoCo id, e.g. one of Ant-v5,"),
        (
            {"train": {"friction": [1.0]}},
            "unknown confounder 'friction' in train; a confounded MuJoCo env allows mass, damping",
        ),
        ({"test": {"mass": []}}, "test['mass']=[] is empty; give at least one scale > 0"),
        ({"train": {"mass": [0.0, 1.0]}}, "train['mass'] holds 0.0; every scale must be finite and > 0"),
        ({"train": {"damping": [-1]}}, "train['damping'] holds -1; every scale must be finite and > 0"),
        ({"train": {"mass": [float("inf")]}}, "train['mass'] holds inf; every scale must be finite"),
        ({"train": {"mass": [1.0, 1.0]}}, "train['mass'] holds 1.0 twice; give each value once"),
        ({"train": {"mass": "1.0"}}, "train['mass']='1.0' is not a list of scales"),
        ({"train": {"mass": 1.0}}, "train['mass']=1.0 is not a list of scales"),
        ({"train": {"mass": [True]}}, "train['mass'] holds True, which is not a number"),
        (
            {"train": [0.5, 1.0]},
            "train=[0.5, 1.0] is not a mapping; give {'mass': [0.75, 1.0, 1.25], 'damping'",
        ),
        ({"reward_fn": 3}, "reward_fn=3 is not callable; give a function (obs, action, next_obs) -> reward"),
    ],
)
def test_bad_input_gives_a_one_line_error_before_any_env_is_built(kwargs, expected, monkeypatch):
    def no_env(*args, **kwargs):
        raise AssertionError("an env was built")

    monkeypatch.setattr(gym, "make", no_env)
    kwargs = {"env_id": "Walker2d-v5", **kwargs}
    assert expected in one_line_error(lambda: make_confounded(**kwargs))


@pytest.mark.parametrize(
    ("name", "kwargs", "expected"),
    [
        (
            "Walker2dHeavy-v0",
            {},
            "name='Walker2dHeavy-v0' is not a domino_envs id; give 'domino_envs/<Name>-v<N>'",
        ),
        ("domino_envs/a b", {}, "name='domino_envs/a b' is not a well-formed gymnasium id"),
        (HALF_CHEETAH, {}, f"name='{HALF_CHEETAH}' is taken by another env (domino_envs.half_cheetah:"),
        ("domino_envs/TestWalker-v0", {"max_episode_steps": 0}, "max_episode_steps=0 must be a positive int"),
    ],
)
def test_bad_registrations_give_a_one_line_error(name, kwargs, expected, registered):
    registered.append(name)
    assert expected in one_line_error(lambda: register_confounded(name, "Walker2d-v5", **kwargs))
    assert gym.spec(HALF_CHEETAH).entry_point == "domino_envs.half_cheetah:HalfCheetahMassDamping"


def test_check_env_id_names_the_registration_helper():
    message = one_line_error(lambda: domino_envs.check_env_id("domino_envs/Walker2d-m-d-v9"))
    assert message.endswith("or an id registered with domino_envs.register_confounded")


# -- the planner needs reward_fn ---------------------------------------------------------------------
MB_WALKER = ["recipe=mb_domino", "env=mujoco", "env.gym_id=Walker2d-v5", "budget=smoke", "progress=false"]
REFUSAL = (
    "error: domino_envs/Walker2d-m-d-v5 has no reward_fn, and the model-based recipe's planner needs the "
    "env's exact reward as a function of (obs, action, next_obs); train it with a PPO recipe "
    "(recipe=ppo_domino), or register it with domino_envs.register_confounded(..., reward_fn=...)"
)


def test_the_model_based_recipe_refuses_an_env_without_reward_fn_before_the_run_starts(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["domino-train"])
    run_dir = tmp_path / "run"
    with pytest.raises(SystemExit) as error:
        main([*MB_WALKER, f"hydra.run.dir={run_dir}"])
    assert str(error.value.code) == REFUSAL
    assert not run_dir.exists()  # refused by the config checks, before Hydra made the run directory


def test_the_model_based_trainer_and_the_planner_refuse_it_too(tmp_path):
    cfg = compose_config([*MB_WALKER, "logger=none"])
    with pytest.raises(ValueError) as error:
        build_trainer(cfg, tmp_path / "run")
    assert f"error: {error.value}" == REFUSAL
    assert not (tmp_path / "run").exists()
    with pytest.raises(ValueError, match=r"^reward_fn=None is not callable; the planner needs"):
        ContextCEMPlanner(torch.nn.Identity(), None, [-1.0], [1.0])


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("env.gym_id=CartPole-v1", "error: env id 'CartPole-v1' is not a MuJoCo env (its entry point is"),
        ("env.train.mass=[]", "error: train['mass']=[] is empty; give at least one scale > 0"),
        ("+env.test.friction=[1.0]", "error: unknown confounder 'friction' in test; a confounded MuJoCo env"),
        (
            "env.train.friction=[1.0]",
            "error: unknown config key 'env.train.friction'; the keys at 'env.train'",
        ),
    ],
)
def test_a_bad_env_config_gives_a_one_line_error_before_the_run_starts(
    override, expected, tmp_path, monkeypatch
):
    monkeypatch.setattr(sys, "argv", ["domino-train"])
    run_dir = tmp_path / "run"
    with pytest.raises(SystemExit) as error:
        main(["recipe=ppo_domino", "env=mujoco", override, "budget=smoke", f"hydra.run.dir={run_dir}"])
    message = str(error.value.code)
    assert message.startswith(expected) and "\n" not in message
    assert not run_dir.exists()
