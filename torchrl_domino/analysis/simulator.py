"""The real simulator as a scorer of action sequences: the returns of open-loop plans played from a state.

Two analyses score plans in the true env rather than in a learned model: ``plan_ranking`` (a run's
candidate plans, from a state restored from an observation) and ``planner_ceiling`` (CEM planning
through the simulator itself, from the env's exact state). They share:

* :func:`open_loop_returns`: each plan played by the env's own ``step`` after a restore, its rewards
  summed until a termination (the planner's ``done_fn`` stops a model's rollout the same way);
* :class:`MujocoState`: a MuJoCo env's exact simulator state (``mjSTATE_INTEGRATION``: time, ``qpos``,
  ``qvel``, activations, the constraint solver's warm start, controls and applied forces), captured and
  restored bit for bit, so a restored env steps as the original would;
* :class:`EnvStepScorer` and :class:`RolloutScorer`: the returns of plans from such a state, through
  ``env.step`` (any MuJoCo env) or through ``mujoco.rollout`` (the domino envs, whose reward and
  termination are functions of the resulting ``qpos`` and ``qvel``: the same numbers, bit for bit,
  without Python in the inner loop and on several threads; ``tests/test_planner_ceiling.py``).
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from mujoco import rollout as mj_rollout

SCORERS = ("auto", "rollout", "step")


def open_loop_returns(env: gym.Env, restore: Callable[[], None], plans: np.ndarray) -> np.ndarray:
    """Cumulative real returns ``[K, T]`` of the open-loop ``plans [K, T, a]``: each plan played by
    ``env.step`` after ``restore()``, entry ``t`` the sum of its first ``t + 1`` rewards. Reward stops at
    a termination: the entries after it repeat the total."""
    cumulative = np.zeros((plans.shape[0], plans.shape[1]))
    for k, plan in enumerate(plans):
        restore()
        total = 0.0
        for t, action in enumerate(plan):
            _, reward, terminated, _, _ = env.step(action)
            total += reward
            cumulative[k, t] = total
            if terminated:
                cumulative[k, t:] = total
                break
    return cumulative


class MujocoState:
    """The exact simulator state of the MuJoCo env ``env`` (its ``model`` and ``data``): :meth:`capture`
    gives it as one float64 vector, :meth:`restore` puts it back."""

    SPEC = mujoco.mjtState.mjSTATE_INTEGRATION

    def __init__(self, env: MujocoEnv) -> None:
        self.model, self.data = env.model, env.data
        self.size = mujoco.mj_stateSize(self.model, self.SPEC)

    def capture(self) -> np.ndarray:
        state = np.empty(self.size)
        mujoco.mj_getState(self.model, self.data, state, self.SPEC)
        return state

    def restore(self, state: np.ndarray) -> None:
        mujoco.mj_setState(self.model, self.data, state, self.SPEC)
        mujoco.mj_forward(self.model, self.data)  # the derived quantities (positions, contacts) follow


class EnvStepScorer:
    """Returns of plans from a :class:`MujocoState` vector through the env's own ``step``
    (:func:`open_loop_returns`); the env is left in that state afterwards."""

    def __init__(self, env: MujocoEnv) -> None:
        self.env, self.simulator = env, MujocoState(env)

    def returns(self, state: np.ndarray, plans: np.ndarray) -> np.ndarray:
        """``[K, T]`` cumulative returns of ``plans [K, T, a]`` played from ``state``."""
        cumulative = open_loop_returns(self.env, lambda: self.simulator.restore(state), plans)
        self.simulator.restore(state)
        return cumulative

    def close(self) -> None:
        pass


class RolloutScorer:
    """The same returns as :class:`EnvStepScorer` through ``mujoco.rollout`` on ``threads`` threads.

    For a domino env (``MujocoConfounded``): each action is held for the env's ``frame_skip`` physics
    steps, as ``env.step`` holds it, and the reward and termination are the env's ``reward_terms`` of
    the root's forward velocity and height after each env step, read off the rolled-out ``qpos`` and
    ``qvel`` (what ``env.step`` computes them from). The env itself is never stepped.
    """

    def __init__(self, env: MujocoEnv, threads: int = 1) -> None:
        if not rollout_scorable(env):
            raise ValueError(
                f"{type(env).__name__} has no reward_terms: mujoco.rollout scores only the domino envs, "
                "whose reward is a function of qpos and qvel; use the step scorer"
            )
        self.env, self.terms = env, env.reward_terms
        self.model, self.frame_skip = env.model, int(env.frame_skip)
        self._scratch = mujoco.MjData(self.model)
        self._datas = [mujoco.MjData(self.model) for _ in range(max(threads, 1))]
        self._pool = mj_rollout.Rollout(nthread=threads if threads > 1 else 0)
        full = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._full_spec = full
        self._qpos = _state_offset(self.model, full, mujoco.mjtState.mjSTATE_QPOS)
        self._qvel = _state_offset(self.model, full, mujoco.mjtState.mjSTATE_QVEL)
        self._z = self._qpos + int(env.excluded_positions)

    def returns(self, state: np.ndarray, plans: np.ndarray) -> np.ndarray:
        """``[K, T]`` cumulative returns of ``plans [K, T, a]`` played from the :class:`MujocoState`
        vector ``state``."""
        mujoco.mj_setState(self.model, self._scratch, state, MujocoState.SPEC)
        initial = np.empty(mujoco.mj_stateSize(self.model, self._full_spec))
        mujoco.mj_getState(self.model, self._scratch, initial, self._full_spec)
        control = np.repeat(plans.astype(np.float64), self.frame_skip, axis=1)
        states, _ = self._pool.rollout(
            self.model,
            self._datas,
            initial[None],
            control,
            initial_warmstart=self._scratch.qacc_warmstart[None].copy(),
        )
        after = states[:, self.frame_skip - 1 :: self.frame_skip]  # [K, T, nstate]: after each env step
        vx, z = after[..., self._qvel], after[..., self._z]
        rewards = self.terms(vx, z, plans)  # as env.step: the float32 action's control cost
        done = self.terms.terminate_when_unhealthy & ~self.terms.healthy(z)
        before_done = (np.cumsum(done, axis=1) - done) == 0  # no termination before this step
        return np.cumsum(np.where(before_done, rewards, 0.0), axis=1)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None


def _state_offset(model: mujoco.MjModel, spec: int, element: int) -> int:
    """Where ``element`` (one ``mjtState`` bit) starts in a state vector of ``spec``: the elements are
    stored in the order of their bits."""
    offset, bit = 0, 1
    while bit < int(element):
        if int(spec) & bit:
            offset += mujoco.mj_stateSize(model, bit)
        bit <<= 1
    return offset


def is_mujoco(env: gym.Env) -> bool:
    return isinstance(env, MujocoEnv)


def rollout_scorable(env: gym.Env) -> bool:
    """Whether :class:`RolloutScorer` can score ``env``: a MuJoCo env with the domino envs' reward terms."""
    return is_mujoco(env) and hasattr(env, "reward_terms") and hasattr(env, "excluded_positions")


def make_scorer(env: MujocoEnv, kind: str = "auto", threads: int = 1) -> EnvStepScorer | RolloutScorer:
    """``kind``: ``"rollout"``, ``"step"``, or ``"auto"`` (``rollout`` where the env allows it)."""
    if kind not in SCORERS:
        raise ValueError(f"scorer={kind!r} is not one of {', '.join(SCORERS)}")
    if kind == "step" or (kind == "auto" and not rollout_scorable(env)):
        return EnvStepScorer(env)
    return RolloutScorer(env, threads)
