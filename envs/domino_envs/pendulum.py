"""Pendulum-m-l (paper Table 3), on gymnasium's classic-control Pendulum-v1 dynamics.

gymnasium's ``PendulumEnv.step`` reads ``self.m`` and ``self.l`` at every step, so the confounders are
the physical mass (nominal 1 kg, scaled by ``mass``) and length (``length`` metres, nominal 1 m); no
other quantity derives from them. The episode is 200 steps, as the paper says.

Observation (3): ``[cos θ, sin θ, θ̇]``. Action: torque in [−2, 2].
Reward (gymnasium's own, from the state *before* the step):
``−(θ² + 0.1·θ̇² + 0.001·u²)`` with θ normalised to [−π, π] and ``u`` the clipped torque.
"""

from __future__ import annotations

from typing import Any

from gymnasium.envs.classic_control.pendulum import PendulumEnv

from domino_envs.array_ops import namespace
from domino_envs.confounded import Confounded
from domino_envs.confounders import ConfounderSpace, Setting, scale

PENDULUM_SET_TRAIN = (0.75, 0.80, 0.85, 0.90, 0.95, 1.0, 1.05, 1.10, 1.15, 1.20, 1.25)
PENDULUM_SET_TEST = (0.50, 0.70, 1.30, 1.50)
NOMINAL_MASS = 1.0  # kg, gymnasium's value


class PendulumMassLength(Confounded, PendulumEnv):
    """``domino_envs/Pendulum-m-l-v0``: mass scale and pole length."""

    confounder_space = ConfounderSpace(
        (
            scale("mass", PENDULUM_SET_TRAIN, PENDULUM_SET_TEST, "scale of the pendulum mass"),
            scale("length", PENDULUM_SET_TRAIN, PENDULUM_SET_TEST, "pendulum length in metres"),
        )
    )

    def __init__(self, render_mode: str | None = None, g: float = 10.0) -> None:
        super().__init__(render_mode=render_mode, g=g)
        self._init_confounders()

    def _apply(self, setting: Setting) -> None:
        self.m = NOMINAL_MASS * setting["mass"]
        self.l = setting["length"]

    def reward_fn(self, obs: Any, action: Any, next_obs: Any) -> Any:
        """The env's reward, batched: ``[..., 3], [..., 1], [..., 3] -> [...]``, numpy or torch."""
        xp = namespace(obs)
        theta = xp.arctan2(obs[..., 1], obs[..., 0])  # already in [−π, π]
        theta_dot = obs[..., 2]
        torque = action[..., 0].clip(-self.max_torque, self.max_torque)
        return -(theta * theta + 0.1 * theta_dot * theta_dot + 0.001 * torque * torque)

    def done_fn(self, next_obs: Any) -> Any:
        """Pendulum never terminates: all-False ``[...]``."""
        return next_obs[..., 0] < -float("inf")
