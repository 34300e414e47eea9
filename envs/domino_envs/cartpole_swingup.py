"""CartPoleSwingUp-f-l (paper Table 3): the cart-pole swing-up of gym-cartpole-swingup.

The paper names the CartPoleSwingUp dynamics of the ``gym-cartpole-swingup`` package. That package is
built on the old ``gym`` API and its gymnasium namesake has other dynamics and needs pygame, so the
dynamics are written here, following the package's equations (explicit Euler, dt = 0.01 s, cart
and pole 0.5 kg each, friction 0.1, g = 9.82) with the push force and pole length as confounders.

Observation (5): ``[x, ẋ, cos θ, sin θ, θ̇]``, θ = 0 upright; the pole starts pointing down.
Action: in [−1, 1], times the push force ``force`` (N, nominal 10).
Reward: ``(1 + cos θ') / 2`` of the state after the step (the package's strictly positive reward).
Terminates when the cart leaves |x| ≤ 2.4. Episodes last 500 steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from domino_envs.confounded import Confounded
from domino_envs.confounders import Confounder, ConfounderSpace, Setting


@dataclass
class CartPolePhysics:
    """Physical constants; ``force`` and ``pole_length`` are the confounders."""

    gravity: float = 9.82
    force: float = 10.0
    pole_length: float = 0.6
    pole_mass: float = 0.5
    cart_mass: float = 0.5
    friction: float = 0.1
    dt: float = 0.01
    x_threshold: float = 2.4

    @property
    def total_mass(self) -> float:
        return self.cart_mass + self.pole_mass

    @property
    def mass_length(self) -> float:
        """Pole mass × length; a property so it always follows a changed length."""
        return self.pole_mass * self.pole_length


class CartPoleSwingUpForceLength(Confounded, gym.Env):
    """``domino_envs/CartPoleSwingUp-f-l-v0``: push force and pole length."""

    metadata = {"render_modes": []}
    confounder_space = ConfounderSpace(
        (
            Confounder(
                "force",
                train=(5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0),
                test=(3.0, 3.5, 16.5, 17.0),
                nominal=10.0,
                doc="push force in newtons",
            ),
            Confounder(
                "length",
                train=(0.40, 0.45, 0.50, 0.55, 0.60),
                test=(0.25, 0.30, 0.70, 0.75),
                nominal=0.6,
                doc="pole length in metres",
            ),
        )
    )

    def __init__(self, render_mode: str | None = None) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r} is not supported; use None")
        self.physics = CartPolePhysics()
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        high = np.full(5, np.finfo(np.float32).max, dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.state = np.zeros(4)  # x, ẋ, θ, θ̇
        self._init_confounders()

    def _apply(self, setting: Setting) -> None:
        self.physics.force = setting["force"]
        self.physics.pole_length = setting["length"]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed, options=options)  # applies a pending setting, seeds np_random
        self.state = self.np_random.normal(loc=[0.0, 0.0, math.pi, 0.0], scale=0.2)
        return self._get_obs(), {"confounders": self.confounders}

    def step(self, action: np.ndarray):
        p = self.physics
        x, x_dot, theta, theta_dot = self.state
        force = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1, 1)) * p.force
        sin, cos = math.sin(theta), math.cos(theta)
        x_acc = (
            -2 * p.mass_length * theta_dot**2 * sin
            + 3 * p.pole_mass * p.gravity * sin * cos
            + 4 * force
            - 4 * p.friction * x_dot
        ) / (4 * p.total_mass - 3 * p.pole_mass * cos**2)
        theta_acc = (
            -3 * p.mass_length * theta_dot**2 * sin * cos
            + 6 * p.total_mass * p.gravity * sin
            + 6 * (force - p.friction * x_dot) * cos
        ) / (4 * p.pole_length * p.total_mass - 3 * p.mass_length * cos**2)
        self.state = np.array(
            [
                x + x_dot * p.dt,
                x_dot + x_acc * p.dt,
                theta + theta_dot * p.dt,
                theta_dot + theta_acc * p.dt,
            ]
        )
        reward = (1.0 + math.cos(self.state[2])) / 2.0
        terminated = bool(abs(self.state[0]) > p.x_threshold)
        return self._get_obs(), reward, terminated, False, {"confounders": self.confounders}

    def _get_obs(self) -> np.ndarray:
        x, x_dot, theta, theta_dot = self.state
        return np.array([x, x_dot, math.cos(theta), math.sin(theta), theta_dot], dtype=np.float32)

    def reward_fn(self, obs: Any, action: Any, next_obs: Any) -> Any:
        """The env's reward, batched: ``[..., 5], [..., 1], [..., 5] -> [...]``, numpy or torch."""
        return (1.0 + next_obs[..., 2]) / 2.0

    def done_fn(self, next_obs: Any) -> Any:
        """Whether the cart left the track: ``[..., 5] -> [...]`` bool."""
        return abs(next_obs[..., 0]) > self.physics.x_threshold
