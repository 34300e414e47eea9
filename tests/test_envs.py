"""Tests of the eight multi-confounded environments in ``domino_envs`` (paper Appendix C, Table 3).

Every expected value here is written out from the paper (or, where the paper has no entry, from the
official code as recorded in the prior-art notes), never read back from ``domino_envs``.
"""

from __future__ import annotations

import itertools
import math
import re
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

import domino_envs
from domino_envs import ENV_IDS, SPLITS

CARTPOLE = "domino_envs/CartPoleSwingUp-f-l-v0"
PENDULUM = "domino_envs/Pendulum-m-l-v0"
HALF_CHEETAH = "domino_envs/HalfCheetah-m-d-v0"
ANT = "domino_envs/Ant-m-d-v0"
SLIM_HUMANOID = "domino_envs/SlimHumanoid-m-d-v0"
HOPPER = "domino_envs/Hopper-m-d-v0"
CRIPPLED_ANT = "domino_envs/CrippledAnt-m-d-v0"
CRIPPLED_HALF_CHEETAH = "domino_envs/CrippledHalfCheetah-m-d-v0"

MUJOCO_IDS = (HALF_CHEETAH, ANT, SLIM_HUMANOID, HOPPER, CRIPPLED_ANT, CRIPPLED_HALF_CHEETAH)
CRIPPLED_IDS = (CRIPPLED_ANT, CRIPPLED_HALF_CHEETAH)

# Paper Table 3 ("Environment parameters used for the multi-confounded experiments"):
# name -> (train set, test set), in the env's confounder order.
_MUJOCO = ((0.75, 0.85, 1.0, 1.15, 1.25), (0.40, 0.50, 1.50, 1.60))
_SLIM = ((0.80, 0.90, 1.0, 1.15, 1.25), (0.60, 0.70, 1.50, 1.60))
_PENDULUM = (
    (0.75, 0.80, 0.85, 0.90, 0.95, 1.0, 1.05, 1.10, 1.15, 1.20, 1.25),
    (0.50, 0.70, 1.30, 1.50),
)
# Hopper has no row in the paper: the official code's sets (they match the Hopper t-SNE caption).
_HOPPER = ((0.5, 0.75, 1.0, 1.25, 1.5), (0.25, 0.375, 1.75, 2.0))
PAPER_TABLE: dict[str, dict[str, tuple[tuple[float, ...], tuple[float, ...]]]] = {
    CARTPOLE: {
        "force": (
            (5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0),
            (3.0, 3.5, 16.5, 17.0),
        ),
        "length": ((0.40, 0.45, 0.50, 0.55, 0.60), (0.25, 0.30, 0.70, 0.75)),
    },
    PENDULUM: {"mass": _PENDULUM, "length": _PENDULUM},
    HALF_CHEETAH: {"mass": _MUJOCO, "damping": _MUJOCO},
    ANT: {"mass": _MUJOCO, "damping": _MUJOCO},
    SLIM_HUMANOID: {"mass": _SLIM, "damping": _SLIM},
    HOPPER: {"mass": _HOPPER, "damping": _HOPPER},
    CRIPPLED_ANT: {"mass": _MUJOCO, "damping": _MUJOCO, "crippled_leg": ((0, 1, 2), (3,))},
    CRIPPLED_HALF_CHEETAH: {
        "mass": _MUJOCO,
        "damping": _MUJOCO,
        "crippled_joint": ((0, 1, 2, 3), (4, 5)),
    },
}

# The unmodified environment: scales 1, no cripple (-1); CartPole's nominal push force and length.
NOMINAL: dict[str, dict[str, float]] = {
    CARTPOLE: {"force": 10.0, "length": 0.6},
    PENDULUM: {"mass": 1.0, "length": 1.0},
    **{env_id: {"mass": 1.0, "damping": 1.0} for env_id in MUJOCO_IDS},
    CRIPPLED_ANT: {"mass": 1.0, "damping": 1.0, "crippled_leg": -1},
    CRIPPLED_HALF_CHEETAH: {"mass": 1.0, "damping": 1.0, "crippled_joint": -1},
}

# A valid non-nominal setting per env (a test setting of Table 3).
MODIFIED: dict[str, dict[str, float]] = {
    CARTPOLE: {"force": 16.5, "length": 0.3},
    PENDULUM: {"mass": 1.3, "length": 0.7},
    **{env_id: {"mass": 1.5, "damping": 0.5} for env_id in MUJOCO_IDS},
    SLIM_HUMANOID: {"mass": 1.5, "damping": 0.6},
    HOPPER: {"mass": 1.75, "damping": 0.375},
    CRIPPLED_ANT: {"mass": 1.5, "damping": 0.5, "crippled_leg": 3},
    CRIPPLED_HALF_CHEETAH: {"mass": 1.5, "damping": 0.5, "crippled_joint": 4},
}

# The actuators a cripple zeroes (CaDM): an Ant leg's pair, or the HalfCheetah joint's own actuator.
CRIPPLED_ACTUATORS: dict[str, tuple[str, dict[int, tuple[int, ...]]]] = {
    CRIPPLED_ANT: ("crippled_leg", {0: (2, 3), 1: (4, 5), 2: (6, 7), 3: (0, 1)}),
    CRIPPLED_HALF_CHEETAH: ("crippled_joint", {joint: (joint,) for joint in range(6)}),
}

# The gymnasium env each domino env is built on, with the arguments that make its dynamics the same.
GYMNASIUM_BASE: dict[str, tuple[str, dict[str, object]]] = {
    PENDULUM: ("Pendulum-v1", {}),
    HALF_CHEETAH: ("HalfCheetah-v5", {}),
    ANT: ("Ant-v5", {"include_cfrc_ext_in_observation": False}),
    HOPPER: ("Hopper-v5", {"terminate_when_unhealthy": False}),
    SLIM_HUMANOID: ("Humanoid-v5", {}),
    CRIPPLED_ANT: ("Ant-v5", {"include_cfrc_ext_in_observation": False}),
    CRIPPLED_HALF_CHEETAH: ("HalfCheetah-v5", {}),
}

# Index of the root height in qpos.
ROOT_Z = {
    HALF_CHEETAH: 1,
    CRIPPLED_HALF_CHEETAH: 1,
    HOPPER: 1,
    ANT: 2,
    CRIPPLED_ANT: 2,
    SLIM_HUMANOID: 2,
}

# The reward of a MuJoCo step from the simulator state after it (the env docs and the prior-art
# notes): forward weight · v_x − control weight · ‖a‖² + alive bonus · [z in the healthy range].
# (forward weight, control weight, alive bonus, healthy z range (None: always), v_x clip or None).
_CHEETAH_REWARD = (1.0, 0.1, 0.0, None, None)
_ANT_REWARD = (1.0, 0.5, 1.0, (0.2, 1.0), None)
REWARD_TERMS = {
    HALF_CHEETAH: _CHEETAH_REWARD,
    CRIPPLED_HALF_CHEETAH: _CHEETAH_REWARD,
    ANT: _ANT_REWARD,
    CRIPPLED_ANT: _ANT_REWARD,
    HOPPER: (1.0, 1e-3, 1.0, None, 10.0),
    SLIM_HUMANOID: (0.25 / 0.015, 0.1, 5.0, (1.0, 2.0), None),
}
# Only the Ants (torso height outside [0.2, 1.0]) and CartPole (|x| > 2.4) terminate.
TERMINATING_IDS = (ANT, CRIPPLED_ANT, CARTPOLE)


@pytest.fixture(autouse=True)
def _outside_the_repo(tmp_path, monkeypatch):
    """MuJoCo appends warnings to MUJOCO_LOG.TXT in the working directory; keep it elsewhere."""
    monkeypatch.chdir(tmp_path)


# -- helpers ---------------------------------------------------------------------------------------
def make(env_id: str):
    """A fresh, unwrapped env."""
    return gym.make(env_id).unwrapped


def is_mujoco(env) -> bool:
    return isinstance(env, MujocoEnv)


def get_state(env):
    if is_mujoco(env):
        return env.data.qpos.copy(), env.data.qvel.copy()
    return np.array(env.state, dtype=np.float64)


def put_state(env, state) -> None:
    if is_mujoco(env):
        env.set_state(*state)
    else:
        env.state = np.array(state, dtype=np.float64)


def full_state(env) -> np.ndarray:
    state = get_state(env)
    return np.concatenate(state) if is_mujoco(env) else state


def transition(env, setting, state, action) -> np.ndarray:
    """The next observation from ``state`` under ``action`` once ``setting`` is in effect."""
    env.set_confounders(setting)
    env.reset(seed=0)
    put_state(env, state)
    return np.asarray(env.step(action)[0], dtype=np.float64)


def fixed_action(env) -> np.ndarray:
    """A deterministic in-bounds action with every entry nonzero and of varying sign."""
    high = env.action_space.high.astype(np.float64)
    signs = np.where(np.arange(high.size) % 2 == 0, 1.0, -0.6)
    return (0.8 * signs * high).astype(env.action_space.dtype)


def physics_of(env) -> tuple:
    """The simulator quantities the confounders act on."""
    if is_mujoco(env):
        model = env.model
        return (
            model.body_mass.copy(),
            model.dof_damping.copy(),
            model.actuator_gear.copy(),
        )
    if hasattr(env, "physics"):
        return (env.physics.force, env.physics.pole_length)
    return (env.m, env.l)


def physics_equal(a: tuple, b: tuple) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def reference_reward(env_id: str, env, action) -> float:
    """The reward of the step just taken, from the simulator state (not for Pendulum)."""
    if env_id == CARTPOLE:
        return (1.0 + math.cos(env.state[2])) / 2.0
    forward, ctrl, bonus, healthy, clip = REWARD_TERMS[env_id]
    vx, z = env.data.qvel[0], env.data.qpos[ROOT_Z[env_id]]
    if clip is not None:
        vx = min(max(vx, -clip), clip)
    alive = healthy is None or healthy[0] <= z <= healthy[1]
    return forward * vx - ctrl * float(np.sum(np.square(action, dtype=np.float64))) + bonus * alive


def reference_termination(env_id: str, env) -> bool:
    if env_id == CARTPOLE:
        return bool(abs(env.state[0]) > 2.4)
    if env_id in (ANT, CRIPPLED_ANT):
        return not 0.2 <= float(env.data.qpos[2]) <= 1.0
    return False


def collect(env_id: str, n: int, seed: int = 0):
    """``n`` random transitions, resetting on terminated or truncated (short episodes)."""
    env = gym.make(env_id, max_episode_steps=150)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    keys = ("obs", "act", "next", "rew", "term", "ref_rew", "ref_term")
    rows: dict[str, list] = {key: [] for key in keys}
    episodes = 1
    for _ in range(n):
        action = env.action_space.sample()
        next_obs, reward, terminated, truncated, _ = env.step(action)
        ref_rew = np.nan if env_id == PENDULUM else reference_reward(env_id, env.unwrapped, action)
        ref_term = reference_termination(env_id, env.unwrapped)
        values = (obs, action, next_obs, reward, terminated, ref_rew, ref_term)
        for key, value in zip(keys, values, strict=True):
            rows[key].append(value)
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
            episodes += 1
    assert episodes > 1
    return env.unwrapped, {key: np.array(value) for key, value in rows.items()}


# -- 1. the confounder space is the paper's table --------------------------------------------------
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_split_sets_equal_paper_table(env_id):
    space = make(env_id).confounder_space
    expected = PAPER_TABLE[env_id]
    assert space.names == tuple(expected)
    for index, split in enumerate(SPLITS):
        assert space.split_sets(split) == {name: sets[index] for name, sets in expected.items()}
    assert {name: space.nominal[name] for name in space.names} == NOMINAL[env_id]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_settings_are_the_cartesian_product_with_stable_ids(env_id):
    first, second = make(env_id).confounder_space, make(env_id).confounder_space
    expected = PAPER_TABLE[env_id]
    next_id = 0
    for index, split in enumerate(SPLITS):
        value_sets = [sets[index] for sets in expected.values()]
        settings = first.settings(split)
        rows = [tuple(setting[name] for name in expected) for setting in settings]
        assert len(rows) == math.prod(len(values) for values in value_sets)
        assert set(rows) == set(itertools.product(*value_sets))
        ids = [first.setting_id(setting) for setting in settings]
        assert ids == [second.setting_id(setting) for setting in second.settings(split)]
        # Train settings are 0..n_train-1 and test settings follow: unique, in settings() order.
        assert ids == list(range(next_id, next_id + len(settings)))
        assert all(first.split_of(setting) == split for setting in settings)
        next_id += len(settings)
    probe = {name: 3.0 for name in first.names}
    probe.update({name: -1 for name in first.names if name.startswith("crippled")})
    assert first.setting_id(probe) == second.setting_id(probe) >= 2**32


# -- 2. every confounder changes the dynamics ------------------------------------------------------
def _single_confounder_cases():
    cases = [
        (CARTPOLE, {"force": 17.0}),
        (CARTPOLE, {"length": 0.25}),
        (PENDULUM, {"mass": 1.5}),
        (PENDULUM, {"length": 1.5}),
    ]
    for env_id in MUJOCO_IDS:
        cases += [(env_id, {"mass": 1.6}), (env_id, {"damping": 1.6})]
    return cases


@pytest.mark.parametrize(("env_id", "change"), _single_confounder_cases())
def test_changed_confounder_changes_next_state(env_id, change):
    env = make(env_id)
    env.reset(seed=1)
    state = get_state(env)
    if not is_mujoco(env):  # a state with velocity, so every term of the dynamics is active
        state = state + 0.5
    action = fixed_action(env)
    nominal = transition(env, NOMINAL[env_id], state, action)
    again = transition(env, NOMINAL[env_id], state, action)
    changed = transition(env, {**NOMINAL[env_id], **change}, state, action)
    np.testing.assert_array_equal(nominal, again)
    assert np.abs(changed - nominal).max() > 1e-6


def _cripple_cases():
    return [
        (env_id, index, actuators)
        for env_id, (_, legs) in CRIPPLED_ACTUATORS.items()
        for index, actuators in legs.items()
    ]


@pytest.mark.parametrize(("env_id", "index", "actuators"), _cripple_cases())
def test_cripple_disables_exactly_its_actuators(env_id, index, actuators):
    name = CRIPPLED_ACTUATORS[env_id][0]
    env = make(env_id)
    env.reset(seed=2)
    state = get_state(env)
    action = fixed_action(env)  # nonzero on every actuator, the crippled ones included
    without_crippled = action.copy()
    without_crippled[list(actuators)] = 0.0
    nominal = transition(env, {name: -1}, state, action)
    crippled = transition(env, {name: index}, state, action)
    assert np.abs(crippled - nominal).max() > 1e-6
    # Crippling is the same as never driving those actuators, and leaves the others alone.
    np.testing.assert_allclose(
        crippled, transition(env, {name: -1}, state, without_crippled), rtol=0, atol=1e-12
    )


# -- 3. the nominal setting is gymnasium's own env -------------------------------------------------
@pytest.mark.parametrize("explicit_nominal", [False, True], ids=["fresh", "set-nominal"])
@pytest.mark.parametrize("env_id", tuple(GYMNASIUM_BASE))
def test_nominal_setting_reproduces_gymnasium(env_id, explicit_nominal):
    base_id, kwargs = GYMNASIUM_BASE[env_id]
    ours, theirs = make(env_id), gym.make(base_id, **kwargs).unwrapped
    if explicit_nominal:  # leave a modified setting first, so restoring the nominal one is tested
        ours.reset(seed=5, options={"confounders": MODIFIED[env_id]})
        ours.set_confounders(NOMINAL[env_id])
    ours.reset(seed=11)
    theirs.reset(seed=11)
    assert ours.confounders == NOMINAL[env_id]
    np.testing.assert_array_equal(full_state(ours), full_state(theirs))
    rng = np.random.default_rng(3)
    low, high = ours.action_space.low, ours.action_space.high
    for _ in range(60):
        action = rng.uniform(low, high).astype(ours.action_space.dtype)
        ours.step(action)
        theirs.step(action)
    np.testing.assert_allclose(full_state(ours), full_state(theirs), rtol=0, atol=1e-10)


# -- 4. reward_fn and done_fn are the env's reward and termination ---------------------------------
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_reward_fn_and_done_fn_match_env(env_id):
    env, data = collect(env_id, 1000)
    batch = (data["obs"], data["act"], data["next"])
    assert data["obs"].ndim == 2 and data["obs"].shape[0] == 1000
    reward = env.reward_fn(*batch)
    assert reward.shape == (1000,)
    np.testing.assert_allclose(reward, data["rew"], rtol=0, atol=1e-5)
    np.testing.assert_array_equal(env.done_fn(data["next"]), data["term"])
    np.testing.assert_array_equal(data["term"], data["ref_term"])
    if env_id != PENDULUM:  # Pendulum's reward and step are gymnasium's own code
        np.testing.assert_allclose(data["rew"], data["ref_rew"], rtol=0, atol=1e-5)
    for dtype in (torch.float32, torch.float64):
        tensors = [torch.as_tensor(array, dtype=dtype) for array in batch]
        reward_t = env.reward_fn(*tensors)
        assert isinstance(reward_t, torch.Tensor) and reward_t.dtype == dtype
        assert reward_t.shape == (1000,)
        np.testing.assert_allclose(reward_t.double().numpy(), data["rew"], rtol=0, atol=1e-5)
        done_t = env.done_fn(tensors[2])
        assert isinstance(done_t, torch.Tensor) and done_t.dtype == torch.bool
        np.testing.assert_array_equal(done_t.numpy(), data["term"])


def _push_off_the_healthy_range(env_id: str, env, direction: float) -> None:
    """A state random actions rarely reach: the torso lifted (or sunk) by 1 m and moving fast
    forward (beyond Hopper's velocity clip), or the cart off either end of the track."""
    if is_mujoco(env):
        qpos, qvel = get_state(env)
        qpos[ROOT_Z[env_id]] += direction
        qvel[:] = 0.0
        qvel[0] = 12.0
        env.set_state(qpos, qvel)
    else:
        env.state = np.array([3.0 * direction, direction, 0.5, 0.0])


@pytest.mark.parametrize("direction", [1.0, -1.0], ids=["up", "down"])
@pytest.mark.parametrize("env_id", (*MUJOCO_IDS, CARTPOLE))
def test_reward_and_termination_off_the_healthy_range(env_id, direction):
    env = make(env_id)
    env.reset(seed=4)
    _push_off_the_healthy_range(env_id, env, direction)
    obs = env._get_obs()
    action = fixed_action(env)
    next_obs, reward, terminated, _, _ = env.step(action)
    expected = reference_termination(env_id, env)
    assert terminated is expected
    if direction > 0:  # a torso 1 m up is outside every healthy range
        assert expected is (env_id in TERMINATING_IDS)
    assert bool(env.done_fn(next_obs[None])[0]) is expected
    assert reward == pytest.approx(reference_reward(env_id, env, action), abs=1e-5)
    np.testing.assert_allclose(
        env.reward_fn(obs[None], action[None], next_obs[None]), [reward], rtol=0, atol=1e-5
    )


def _cartpole_swingup_step(state, action: float, force: float, length: float) -> np.ndarray:
    """One step of gym-cartpole-swingup's equations for a push ``force`` and pole ``length``: cart
    and pole 0.5 kg, friction 0.1, g 9.82, dt 0.01; positions advance with the old velocities."""
    x, x_dot, theta, theta_dot = state
    pole_mass, total_mass, friction, gravity, dt = 0.5, 1.0, 0.1, 9.82, 0.01
    push = float(np.clip(action, -1.0, 1.0)) * force
    sin, cos = math.sin(theta), math.cos(theta)
    m_p_l = pole_mass * length
    x_acc = (
        -2 * m_p_l * theta_dot**2 * sin
        + 3 * pole_mass * gravity * sin * cos
        + 4 * push
        - 4 * friction * x_dot
    ) / (4 * total_mass - 3 * pole_mass * cos**2)
    theta_acc = (
        -3 * m_p_l * theta_dot**2 * sin * cos
        + 6 * total_mass * gravity * sin
        + 6 * (push - friction * x_dot) * cos
    ) / (4 * length * total_mass - 3 * m_p_l * cos**2)
    return np.array([x + x_dot * dt, x_dot + x_acc * dt, theta + theta_dot * dt, theta_dot + theta_acc * dt])


@pytest.mark.parametrize("setting", [NOMINAL[CARTPOLE], MODIFIED[CARTPOLE]], ids=["nominal", "test"])
def test_cartpole_follows_the_swingup_package_dynamics(setting):
    env = make(CARTPOLE)
    env.reset(seed=6, options={"confounders": setting})
    rng = np.random.default_rng(6)
    state = np.array(env.state)
    for _ in range(60):
        action = rng.uniform(-1.0, 1.0, size=1).astype(np.float32)
        obs = env.step(action)[0]
        state = _cartpole_swingup_step(state, action[0], setting["force"], setting["length"])
        np.testing.assert_allclose(env.state, state, rtol=0, atol=1e-12)
    expected_obs = [state[0], state[1], math.cos(state[2]), math.sin(state[2]), state[3]]
    np.testing.assert_allclose(obs, expected_obs, rtol=1e-6, atol=1e-6)


def test_importing_domino_envs_does_not_import_torch():
    code = "import domino_envs, sys; assert 'torch' not in sys.modules, 'torch was imported'"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert result.returncode == 0, result.stderr


# -- 5. scaling is always from the nominal model ---------------------------------------------------
def _nominal_model(env_id: str):
    return make(env_id).model


@pytest.mark.parametrize("env_id", MUJOCO_IDS)
def test_scaling_never_compounds_across_resets(env_id):
    nominal = _nominal_model(env_id)
    env = make(env_id)
    env.set_confounders({"mass": 2.0, "damping": 0.5})
    for seed in range(3):
        env.reset(seed=seed)
    model = env.model
    np.testing.assert_allclose(model.body_mass, nominal.body_mass * 2.0, rtol=1e-12)
    np.testing.assert_allclose(model.body_inertia, nominal.body_inertia * 2.0, rtol=1e-12)
    np.testing.assert_allclose(model.dof_damping, nominal.dof_damping * 0.5, rtol=1e-12)
    # Derived constants follow the new masses (mj_setConst ran): the world's subtree is everything.
    assert model.body_subtreemass[0] == pytest.approx(2.0 * nominal.body_subtreemass[0], rel=1e-12)
    np.testing.assert_allclose(model.body_subtreemass, 2.0 * nominal.body_subtreemass, rtol=1e-12)
    env.reset(seed=3, options={"confounders": {"mass": 1.0, "damping": 1.0}})
    np.testing.assert_array_equal(model.body_mass, nominal.body_mass)
    np.testing.assert_array_equal(model.body_inertia, nominal.body_inertia)
    np.testing.assert_array_equal(model.dof_damping, nominal.dof_damping)
    np.testing.assert_allclose(model.body_subtreemass, nominal.body_subtreemass, rtol=1e-12)


@pytest.mark.parametrize("env_id", CRIPPLED_IDS)
def test_cripple_is_restored_when_changed(env_id):
    name, legs = CRIPPLED_ACTUATORS[env_id]
    nominal_gear = _nominal_model(env_id).actuator_gear.copy()
    env = make(env_id)
    for index in (0, 1, 1, -1):
        env.reset(seed=0, options={"confounders": {name: index}})
        expected = nominal_gear.copy()
        if index != -1:
            expected[list(legs[index]), :] = 0.0
        np.testing.assert_array_equal(env.model.actuator_gear, expected)


@pytest.mark.parametrize(
    ("env_id", "setting"),
    [(PENDULUM, {"mass": 2.0, "length": 0.5}), (CARTPOLE, {"force": 3.0, "length": 0.75})],
)
def test_classic_control_setting_is_absolute(env_id, setting):
    """Pendulum's m (kg, nominal 1) and l (m); CartPole's push force (N) and pole length (m)."""
    env = make(env_id)
    env.set_confounders(setting)
    for seed in range(3):
        env.reset(seed=seed)
    assert physics_of(env) == tuple(setting.values())
    env.reset(options={"confounders": NOMINAL[env_id]})
    assert physics_of(env) == tuple(NOMINAL[env_id].values())


# -- 6. bad values are rejected with a clear message -----------------------------------------------
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_unknown_confounder_name_is_rejected(env_id):
    env = make(env_id)
    with pytest.raises(ValueError, match="bogus") as excinfo:
        env.set_confounders({"bogus": 1.0})
    for name in PAPER_TABLE[env_id]:
        assert name in str(excinfo.value)
    with pytest.raises(ValueError, match="bogus"):
        env.reset(options={"confounders": {"bogus": 1.0}})


@pytest.mark.parametrize(
    "bad", [0, -1, 0.0, -0.5, float("nan"), float("inf"), -float("inf"), "heavy", "1.5", True, None]
)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_bad_scale_is_rejected(env_id, bad):
    env = make(env_id)
    for name in PAPER_TABLE[env_id]:
        if name.startswith("crippled"):
            continue
        with pytest.raises(ValueError, match=re.escape(f"{name}={bad!r}")):
            env.set_confounders({name: bad})


@pytest.mark.parametrize(
    ("env_id", "bad"),
    [
        (CRIPPLED_ANT, 4),
        (CRIPPLED_ANT, 0.5),
        (CRIPPLED_ANT, -2),
        (CRIPPLED_ANT, float("nan")),
        (CRIPPLED_ANT, "1"),
        (CRIPPLED_ANT, True),
        (CRIPPLED_HALF_CHEETAH, 6),
        (CRIPPLED_HALF_CHEETAH, 2.5),
    ],
)
def test_bad_cripple_index_is_rejected(env_id, bad):
    name = CRIPPLED_ACTUATORS[env_id][0]
    env = make(env_id)
    with pytest.raises(ValueError, match=re.escape(f"{name}={bad!r}")):
        env.set_confounders({name: bad})


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_rejected_value_keeps_the_pending_setting(env_id):
    env = make(env_id)
    env.set_confounders(MODIFIED[env_id])
    first = next(iter(PAPER_TABLE[env_id]))
    with pytest.raises(ValueError):
        env.set_confounders({first: -1.0})
    env.reset(seed=0)
    assert env.confounders == MODIFIED[env_id]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_valid_values_outside_both_splits_are_accepted(env_id):
    env = make(env_id)
    probe = {name: 3.0 for name in PAPER_TABLE[env_id] if not name.startswith("crippled")}
    env.reset(seed=0, options={"confounders": probe})
    assert env.confounders == {**NOMINAL[env_id], **probe}
    assert env.confounder_space.split_of(env.confounders) is None
    if is_mujoco(env):
        nominal = _nominal_model(env_id)
        np.testing.assert_allclose(env.model.body_mass, 3.0 * nominal.body_mass, rtol=1e-12)


# -- 7. when a setting takes effect ----------------------------------------------------------------
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_setting_takes_effect_at_the_next_reset(env_id):
    env = make(env_id)
    env.reset(seed=0)
    assert env.confounders == NOMINAL[env_id]
    nominal_physics = physics_of(env)
    env.set_confounders(MODIFIED[env_id])
    # Pending: neither the reported setting nor the simulator change before the reset.
    assert env.confounders == NOMINAL[env_id]
    assert physics_equal(physics_of(env), nominal_physics)
    env.step(fixed_action(env))
    assert physics_equal(physics_of(env), nominal_physics)
    env.reset(seed=1)
    assert env.confounders == MODIFIED[env_id]
    modified_physics = physics_of(env)
    assert not physics_equal(modified_physics, nominal_physics)
    # The setting stays for later resets, and the returned mapping is a copy.
    env.confounders["mass" if "mass" in MODIFIED[env_id] else "force"] = 99.0
    env.reset(seed=2)
    assert env.confounders == MODIFIED[env_id]
    assert physics_equal(physics_of(env), modified_physics)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_reset_options_apply_the_setting(env_id):
    env = make(env_id)
    fresh = make(env_id)
    env.reset(seed=0, options={"confounders": MODIFIED[env_id]})
    assert env.confounders == MODIFIED[env_id]
    fresh.set_confounders(MODIFIED[env_id])
    fresh.reset(seed=0)
    assert physics_equal(physics_of(env), physics_of(fresh))
    np.testing.assert_array_equal(full_state(env), full_state(fresh))
    # A partial mapping is completed from the setting in effect.
    first = next(iter(PAPER_TABLE[env_id]))
    env.reset(seed=0, options={"confounders": {first: NOMINAL[env_id][first]}})
    assert env.confounders == {**MODIFIED[env_id], first: NOMINAL[env_id][first]}


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_partial_updates_before_a_reset_accumulate(env_id):
    env = make(env_id)
    env.reset(seed=0)
    for name, value in MODIFIED[env_id].items():
        env.set_confounders({name: value})
    env.reset(seed=0)
    assert env.confounders == MODIFIED[env_id]


def test_every_env_is_registered_and_tested():
    assert set(ENV_IDS) == set(PAPER_TABLE) == set(NOMINAL) == set(MODIFIED)
    assert domino_envs.check_env_id(ANT) == ANT
    with pytest.raises(ValueError, match="Ant-v9"):
        domino_envs.check_env_id("domino_envs/Ant-v9")
