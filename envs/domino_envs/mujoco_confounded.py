"""Mass, damping and crippling confounders for gymnasium's MuJoCo v5 environments (Appendix C).

At each reset where a new setting is pending, the mixin sets

* ``body_mass`` and ``body_inertia``  = nominal × ``mass``    (every body; the inertia scales with the
  mass, or the bodies would get heavier in translation only),
* ``dof_damping``                     = nominal × ``damping`` (every dof),
* ``actuator_gear`` of the crippled actuators = 0 (a crippled leg or joint exerts no force),

always from the stored nominal arrays, so scaling never compounds across resets. It then runs
``mj_setConst`` so MuJoCo's derived constants (``body_subtreemass``, inverse weights, ``actuator_acc0``)
follow the new masses. ``mj_setConst`` overwrites ``qpos`` with ``qpos0``, so it runs *before*
gymnasium's state reset. :class:`MujocoScaling` holds these rules, once, for any ``MujocoEnv``: the
eight envs and ``domino_envs.make_confounded`` share it.

What ``mass`` scales is the constructor's ``mass_scales`` (``gymnasium.make(id, mass_scales=...)``):

* ``"mass_and_inertia"`` (the default): ``body_mass`` and ``body_inertia``, as above;
* ``"body_mass"``: ``body_mass`` only; ``body_inertia`` stays nominal. This is the official DOMINO
  code's rule (YaoMarkMu/DOMINO_MB-MetaRL, ``domino/envs/half_cheetah_env.py``: ``change_env`` sets
  ``self.model.body_mass[:]`` to the original masses × ``mass_scale`` and leaves the inertia);
  ``mj_setConst`` still runs.

Any other value raises a one-line ``ValueError`` at construction, before the model is built.

The rewards are the locomotion rewards of the T-MCL / CaDM line (see ``LocomotionReward``): a function of
``(obs, action, next_obs)`` only, so a model-based planner can score imagined transitions with exactly
the env's reward.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import mujoco
import numpy as np

from domino_envs.array_ops import indicator, square_norm
from domino_envs.confounded import Confounded
from domino_envs.confounders import ConfounderSpace, Setting
from domino_envs.mujoco_model import load_model

NO_CRIPPLE = -1

# What the ``mass`` confounder scales (``MujocoScaling(mass_scales=...)``; the module docstring).
MASS_AND_INERTIA = "mass_and_inertia"
BODY_MASS = "body_mass"
MASS_SCALES = (MASS_AND_INERTIA, BODY_MASS)


def check_mass_scales(mass_scales: object) -> str:
    """Returns ``mass_scales`` if it is one of :data:`MASS_SCALES`, else raises a one-line ``ValueError``."""
    if not isinstance(mass_scales, str) or mass_scales not in MASS_SCALES:
        raise ValueError(
            f"mass_scales={mass_scales!r} is not one of {', '.join(map(repr, MASS_SCALES))}: "
            f"{MASS_AND_INERTIA!r} scales body_mass and body_inertia, {BODY_MASS!r} body_mass only"
        )
    return mass_scales


@dataclass(frozen=True)
class LocomotionReward:
    """``r = forward_weight·v_x − ctrl_weight·‖a‖² + alive_bonus·[z_min ≤ z ≤ z_max]``.

    ``v_x`` is the root's forward velocity after the step (``qvel[0]``, clipped to
    ``±velocity_clip`` where the observation clips it) and ``z`` the root height after the step (the
    first observed position). With ``healthy_z=None`` the alive bonus is paid on every step.
    """

    forward_weight: float
    ctrl_weight: float
    alive_bonus: float = 0.0
    healthy_z: tuple[float, float] | None = None
    velocity_clip: float | None = None
    terminate_when_unhealthy: bool = False

    def forward_velocity(self, vx: Any) -> Any:
        if self.velocity_clip is None:
            return vx
        return vx.clip(-self.velocity_clip, self.velocity_clip)

    def healthy(self, z: Any) -> Any:
        if self.healthy_z is None:
            return z == z  # all-True of the right shape (NaN counts as unhealthy)
        low, high = self.healthy_z
        return (z >= low) & (z <= high)

    def __call__(self, vx: Any, z: Any, action: Any) -> Any:
        reward = self.forward_weight * self.forward_velocity(vx)
        reward = reward - self.ctrl_weight * square_norm(action)
        if self.alive_bonus:
            reward = reward + self.alive_bonus * indicator(self.healthy(z), action)
        return reward


class MujocoScaling(Confounded):
    """Mixin put before any gymnasium ``MujocoEnv`` subclass in the bases: the confounders' physics.

    It stores the nominal ``body_mass``, ``body_inertia``, ``dof_damping`` and ``actuator_gear`` once the
    model exists and, at each reset with a pending setting, applies the rules of this module's docstring
    (``mass``, ``damping`` and, where ``cripple_name`` is set, the cripple), then ``mj_setConst``. It
    compiles the model with ``domino_envs.mujoco_model.load_model`` (the same masses, without mujoco's
    ``settotalmass`` warning at every env creation) and leaves ``step`` and the reward to the gymnasium
    env: :class:`MujocoConfounded` adds the locomotion
    reward of the eight envs, ``domino_envs.any_mujoco`` keeps any MuJoCo env's own.

    Subclasses set ``confounder_space`` (with ``mass`` and ``damping``), ``gym_kwargs`` (arguments to the
    gymnasium env) and, for crippled envs, ``cripple_name`` and ``crippled_actuators``.

    Args:
        mass_scales: what ``mass`` scales: ``"mass_and_inertia"`` (the default) or ``"body_mass"`` (the
            official DOMINO code's rule; see the module docstring). Kept as ``self.mass_scales``.
        **kwargs: the gymnasium env's arguments (over ``gym_kwargs``).
    """

    confounder_space: ClassVar[ConfounderSpace]
    gym_kwargs: ClassVar[dict[str, Any]] = {}
    cripple_name: ClassVar[str | None] = None
    crippled_actuators: ClassVar[Mapping[int, tuple[int, ...]]] = {}

    def __init__(self, *, mass_scales: str = MASS_AND_INERTIA, **kwargs: Any) -> None:
        self.mass_scales = check_mass_scales(mass_scales)  # before the model is built
        super().__init__(**{**self.gym_kwargs, **kwargs})  # type: ignore[call-arg]
        model = self.model  # type: ignore[attr-defined]
        self._nominal_arrays = {
            "body_mass": model.body_mass.copy(),
            "body_inertia": model.body_inertia.copy(),
            "dof_damping": model.dof_damping.copy(),
            "actuator_gear": model.actuator_gear.copy(),
        }
        self._init_confounders()

    def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        """gymnasium's model and data, compiled by :func:`~domino_envs.mujoco_model.load_model` (no
        ``settotalmass`` warning, the same masses)."""
        model = load_model(self.fullpath)  # type: ignore[attr-defined]
        # As gymnasium's own: only grow the offscreen framebuffer, never below the XML's size.
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)  # type: ignore[attr-defined]
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)  # type: ignore[attr-defined]
        return model, mujoco.MjData(model)

    def _apply(self, setting: Setting) -> None:
        model, data = self.model, self.data  # type: ignore[attr-defined]
        nominal = self._nominal_arrays
        model.body_mass[:] = nominal["body_mass"] * setting["mass"]
        inertia_scale = setting["mass"] if self.mass_scales == MASS_AND_INERTIA else 1.0
        model.body_inertia[:] = nominal["body_inertia"] * inertia_scale
        model.dof_damping[:] = nominal["dof_damping"] * setting["damping"]
        model.actuator_gear[:] = nominal["actuator_gear"]
        if self.cripple_name is not None:
            crippled = int(setting[self.cripple_name])
            if crippled != NO_CRIPPLE:
                model.actuator_gear[list(self.crippled_actuators[crippled]), :] = 0.0
        mujoco.mj_setConst(model, data)


class MujocoConfounded(MujocoScaling):
    """:class:`MujocoScaling` with the eight envs' locomotion reward, ``reward_fn`` and ``done_fn``.

    Subclasses also set ``reward_terms`` and ``excluded_positions`` (how many leading ``qpos`` entries
    the observation drops: x, or x and y).
    """

    reward_terms: ClassVar[LocomotionReward]
    excluded_positions: ClassVar[int]

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        # Observation layout: qpos[excluded:] then qvel. The root height is qpos[excluded], the first
        # observed entry; the forward velocity qvel[0] follows the observed positions.
        self._obs_z = 0
        self._obs_vx = self.model.nq - self.excluded_positions  # type: ignore[attr-defined]

    # -- dynamics and reward --------------------------------------------------------------------
    def step(self, action: np.ndarray):
        self.do_simulation(action, self.frame_skip)  # type: ignore[attr-defined]
        observation = self._get_obs()  # type: ignore[attr-defined]
        # The env's reward reads the simulator state; reward_fn reads observations. Tests hold the
        # two equal, which is what keeps the observation indices honest.
        qpos, qvel = self.data.qpos, self.data.qvel  # type: ignore[attr-defined]
        z = qpos[self.excluded_positions]
        terms = self.reward_terms
        action = np.asarray(action)
        reward = float(terms(np.asarray(qvel[0]), np.asarray(z), action[None])[0])
        terminated = bool(terms.terminate_when_unhealthy and not terms.healthy(z))
        info = {"x_position": qpos[0], "x_velocity": qvel[0], "confounders": self.confounders}
        if self.render_mode == "human":  # type: ignore[attr-defined]
            self.render()  # type: ignore[attr-defined]
        return observation, reward, terminated, False, info

    def reward_fn(self, obs: Any, action: Any, next_obs: Any) -> Any:
        """The env's reward of a transition, batched: ``[..., obs_dim], [..., act_dim] -> [...]``.

        Works on numpy arrays and torch tensors alike and equals the reward ``step`` returns.
        """
        return self.reward_terms(next_obs[..., self._obs_vx], next_obs[..., self._obs_z], action)

    def done_fn(self, next_obs: Any) -> Any:
        """Whether the env terminates on reaching ``next_obs``: ``[..., obs_dim] -> [...]`` bool."""
        z = next_obs[..., self._obs_z]
        if not self.reward_terms.terminate_when_unhealthy:
            return z < -np.inf  # all-False, of the input's array type and shape
        return ~self.reward_terms.healthy(z)
