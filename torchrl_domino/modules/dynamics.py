"""The contextual transition model f_ϕ of DOMINO (paper Sec. 4.2, Eq. 9; Appendix D.1).

``f_ϕ(s_{t+1} | s_t, a_t, c_0..c_N)`` is a Gaussian over the state change ``Δ = s_{t+1} − s_t``. The
network works in normalised units: inputs ``(s, a)`` and targets ``Δ`` are standardised with statistics
fitted on data (stored as buffers), as in PETS and T-MCL.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812  (the conventional alias)
from tensordict import TensorDict
from tensordict.nn import EnsembleModule, TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.modules import MLP

from torchrl_domino import keys
from torchrl_domino.modules.normalizer import Normalizer
from torchrl_domino.utils.checks import check_positive_ints

CONTEXT_MODES = ("input", "heads", "none")


def soft_clamp_log_var(raw: Tensor, min_log_var: Tensor, max_log_var: Tensor) -> Tensor:
    """Smoothly bounds a log-variance between learnable limits (PETS, T-MCL)."""
    log_var = max_log_var - F.softplus(max_log_var - raw)
    return min_log_var + F.softplus(log_var - min_log_var)


class DynamicsCore(nn.Module):
    """Trunk and heads on normalised inputs: ``x [*, o+a], context [*, C] -> mean, log_var [*, K, o]``.

    * trunk: ``depth`` hidden layers of ``hidden_size`` units with Swish (SiLU) activations (paper: 4 × 200);
    * ``num_heads`` heads (T-MCL and the paper: 3), each a single linear layer giving mean and
      log-variance; the K heads are one ``Linear`` whose output is split per head;
    * ``context_mode``: ``"input"`` concatenates the context to ``(s, a)`` (CaDM, and the paper's
      Appendix D.1), ``"heads"`` concatenates it to the trunk's features before the heads (T-MCL),
      ``"none"`` ignores it (PETS-like);
    * the log-variance is soft-clamped between learnable ``min_log_var``/``max_log_var``
      (initialised at −10 and 0.5).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        context_size: int,
        context_mode: str = "input",
        num_heads: int = 3,
        hidden_size: int = 200,
        depth: int = 4,
    ) -> None:
        super().__init__()
        if context_mode not in CONTEXT_MODES:
            raise ValueError(f"context_mode={context_mode!r} is not allowed; choose one of {CONTEXT_MODES}")
        if context_mode != "none" and context_size < 1:
            raise ValueError(f"context_mode={context_mode!r} needs context_size >= 1, got {context_size}")
        check_positive_ints(num_heads=num_heads, hidden_size=hidden_size, depth=depth)
        self.obs_dim = obs_dim
        self.context_mode = context_mode
        self.num_heads = num_heads
        context_size = context_size if context_mode != "none" else 0
        trunk_in = obs_dim + act_dim + (context_size if context_mode == "input" else 0)
        self.trunk = MLP(
            in_features=trunk_in,
            out_features=hidden_size,
            num_cells=[hidden_size] * (depth - 1),
            activation_class=nn.SiLU,
            activate_last_layer=True,
        )
        head_in = hidden_size + (context_size if context_mode == "heads" else 0)
        self.heads = nn.Linear(head_in, num_heads * 2 * obs_dim)
        self.max_log_var = nn.Parameter(torch.full((obs_dim,), 0.5))
        self.min_log_var = nn.Parameter(torch.full((obs_dim,), -10.0))

    def forward(self, x: Tensor, context: Tensor | None = None) -> tuple[Tensor, Tensor]:
        if self.context_mode == "input":
            x = torch.cat([x, context.expand(*x.shape[:-1], context.shape[-1])], dim=-1)
        features = self.trunk(x)
        if self.context_mode == "heads":
            context = context.expand(*features.shape[:-1], context.shape[-1])
            features = torch.cat([features, context], dim=-1)
        # float32 out of the last matmul: under bfloat16 autocast the log-variance clamp and the
        # losses keep their precision (a no-op in float32)
        out = self.heads(features).float().unflatten(-1, (self.num_heads, 2, self.obs_dim))
        mean, raw_log_var = out.unbind(-2)
        return mean, soft_clamp_log_var(raw_log_var, self.min_log_var, self.max_log_var)


class ContextualDynamicsNet(nn.Module):
    """Normalisation + one core, or an ensemble of cores vmapped with ``tensordict.nn.EnsembleModule``.

    ``forward(observation [*, o], action [*, a], context [*, N, m] | None)`` returns the mean and
    log-variance of the *normalised* state change, ``[*, E, K, o]`` (E ensemble members, K heads;
    E = 1 without an ensemble). The normalisers are shared by the members: they hold data statistics,
    not learned parameters.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        context_size: int = 0,
        context_mode: str = "input",
        num_heads: int = 3,
        hidden_size: int = 200,
        depth: int = 4,
        ensemble_size: int = 1,
    ) -> None:
        super().__init__()
        check_positive_ints(ensemble_size=ensemble_size)
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.context_size = context_size if context_mode != "none" else 0
        self.ensemble_size = ensemble_size
        self.input_normalizer = Normalizer(obs_dim + act_dim)
        self.delta_normalizer = Normalizer(obs_dim)
        core = DynamicsCore(obs_dim, act_dim, context_size, context_mode, num_heads, hidden_size, depth)
        self.num_heads = num_heads
        self.context_mode = context_mode
        if ensemble_size == 1:
            self.core = core
        else:
            in_keys = ["x"] if context_mode == "none" else ["x", "context"]
            self.core = EnsembleModule(
                TensorDictModule(core, in_keys=in_keys, out_keys=["mean", "log_var"]),
                num_copies=ensemble_size,
            )

    def _core_forward(self, x: Tensor, context: Tensor | None) -> tuple[Tensor, Tensor]:
        if self.ensemble_size == 1:
            mean, log_var = self.core(x, context)
            return mean.unsqueeze(-3), log_var.unsqueeze(-3)
        batch = x.shape[:-1]
        inputs = {"x": x} if context is None else {"x": x, "context": context.expand(*batch, -1)}
        out = self.core(TensorDict(inputs, batch_size=batch))
        # EnsembleModule stacks the members first: [E, *batch, K, o] -> [*batch, E, K, o].
        return out["mean"].movedim(0, -3), out["log_var"].movedim(0, -3)

    def forward(
        self, observation: Tensor, action: Tensor, context: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        x = self.input_normalizer(torch.cat([observation, action], dim=-1))
        if self.context_mode == "none":
            context = None
        elif context is None:
            raise ValueError(f"context_mode={self.context_mode!r} needs a context")
        else:
            context = context.flatten(-2)  # [*, N, m] -> [*, N·m]
        return self._core_forward(x, context)

    def member_parameters(self) -> dict[str, Tensor]:
        """Every member's parameters stacked ``[E, ...]``, by the core's names (``"trunk.0.weight"``,
        ``"heads.bias"``, ``"min_log_var"``): the ensemble's ``params_td``, or the single core's
        parameters with a leading dim of 1. Views: they follow training."""
        if self.ensemble_size == 1:
            return {name: param.unsqueeze(0) for name, param in self.core.named_parameters()}
        stacked = self.core.params_td.items(include_nested=True, leaves_only=True)
        return {".".join(key[1:]): value for key, value in stacked}  # key[0] is the wrapper's "module"

    def log_var_bound_penalty(self) -> Tensor:
        """``Σ max_log_var − Σ min_log_var`` over members: keeps the learnable bounds tight."""
        if self.ensemble_size == 1:
            return self.core.max_log_var.sum() - self.core.min_log_var.sum()
        params = self.core.params_td
        return params["module", "max_log_var"].sum() - params["module", "min_log_var"].sum()


class ContextualDynamics(TensorDictModule):
    """``f_ϕ`` as a TensorDictModule.

    Reads ``observation``, ``action`` and (unless ``context_mode="none"``) ``context``
    ``[*, N, m]``; writes ``delta_mean`` and ``delta_log_var``, ``[*, E, K, o]``: the Gaussian over the
    normalised state change for each ensemble member and head. ``predict`` gives it in state units.

    Args:
        obs_dim, act_dim: sizes of ``s`` and ``a``.
        context_size: ``N·m``, the flattened context size (0 for ``context_mode="none"``).
        context_mode: where the context enters: ``"input"`` (CaDM; the paper's concatenation of state,
            action and context), ``"heads"`` (T-MCL) or ``"none"``.
        num_heads: prediction heads K (paper and T-MCL: 3).
        hidden_size, depth: the trunk (paper: 4 hidden layers of 200, Swish).
        ensemble_size: E members, vmapped over stacked parameters (``tensordict.nn.EnsembleModule``).

    Fit the normalisers with ``fit_normalizers(observation, action, next_observation)`` on the data
    before training; they are buffers, saved with the ``state_dict``.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        context_size: int = 0,
        context_mode: str = "input",
        num_heads: int = 3,
        hidden_size: int = 200,
        depth: int = 4,
        ensemble_size: int = 1,
        observation_key: NestedKey = keys.OBSERVATION,
        action_key: NestedKey = keys.ACTION,
        context_key: NestedKey = keys.CONTEXT,
        out_keys: tuple[NestedKey, NestedKey] = (keys.DELTA_MEAN, keys.DELTA_LOG_VAR),
    ) -> None:
        net = ContextualDynamicsNet(
            obs_dim, act_dim, context_size, context_mode, num_heads, hidden_size, depth, ensemble_size
        )
        in_keys = [observation_key, action_key]
        if context_mode != "none":
            in_keys.append(context_key)
        super().__init__(net, in_keys=in_keys, out_keys=list(out_keys))

    @property
    def num_heads(self) -> int:
        return self.module.num_heads

    @property
    def ensemble_size(self) -> int:
        return self.module.ensemble_size

    @property
    def context_mode(self) -> str:
        return self.module.context_mode

    @torch.no_grad()
    def fit_normalizers(
        self, observation: Tensor, action: Tensor, next_observation: Tensor, mask: Tensor | None = None
    ) -> None:
        """Fits the input ``(s, a)`` and target ``Δ = s' − s`` statistics on ``[..., dim]`` data."""
        net = self.module
        net.input_normalizer.fit(torch.cat([observation, action], dim=-1), mask)
        net.delta_normalizer.fit(next_observation - observation, mask)

    def normalized_delta(self, observation: Tensor, next_observation: Tensor) -> Tensor:
        """The training target: ``(s' − s − mean) / std``, ``[*, o]``."""
        return self.module.delta_normalizer(next_observation - observation)

    def predict_delta(
        self, observation: Tensor, action: Tensor, context: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """Mean and variance of the state change ``s' − s`` in state units, ``[*, E, K, o]`` each.

        This is the interface a planner needs; anything with ``predict_delta``, ``num_heads`` and
        ``ensemble_size`` can stand in for the learned model (a known model, in tests).
        """
        mean, log_var = self.module(observation, action, context)
        normalizer = self.module.delta_normalizer
        return normalizer.inverse(mean), log_var.exp() * normalizer.std**2

    def predict(
        self, observation: Tensor, action: Tensor, context: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """Mean and variance of the next state in state units, ``[*, E, K, o]`` each."""
        delta, var = self.predict_delta(observation, action, context)
        return observation.unsqueeze(-2).unsqueeze(-2) + delta, var

    def log_var_bound_penalty(self) -> Tensor:
        return self.module.log_var_bound_penalty()
