"""PPO's actor π(a | s, c_0…c_N) and critic V(s, c_0…c_N) over the observation and the context
(Algorithm 2, App. D.2), built from TorchRL's ``ProbabilisticActor`` and ``ValueOperator``."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import Tensor, nn
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from torchrl_domino import keys
from torchrl_domino.modules.running_normalizer import RunningNormalizer
from torchrl_domino.modules.tanh_normal import (
    TanhBounds,
    tanh_normal_deterministic,
    tanh_normal_draw,
    tanh_normal_log_prob_bounded,
)


class ContextConditionedMLP(nn.Module):
    """An MLP on ``[s, flatten(c)]``: ``observation [*, o]`` and ``context [*, N, m]`` → ``[*, out]``.

    ``context_size == 0`` (plain PPO) takes the observation alone. With ``normalize_inputs`` the input
    ``[s, flatten(c)]`` is standardised by a :class:`RunningNormalizer` first, whose statistics move only
    when :meth:`update_input_norm` is called (the PPO trainer calls it after each iteration's update), so
    a learned context of any scale and the oracle's ``[−1, 1]`` enter the MLP alike.
    """

    def __init__(
        self,
        obs_dim: int,
        context_size: int,
        out_features: int,
        hidden_sizes: Sequence[int] = (64, 64),
        activation: type[nn.Module] = nn.Tanh,
        normalize_inputs: bool = False,
    ) -> None:
        super().__init__()
        self.context_size = context_size
        self.input_norm = RunningNormalizer(obs_dim + context_size) if normalize_inputs else None
        self.mlp = MLP(
            in_features=obs_dim + context_size,
            out_features=out_features,
            num_cells=list(hidden_sizes),
            activation_class=activation,
        )

    def _inputs(self, observation: Tensor, context: Tensor | None) -> Tensor:
        if self.context_size:
            return torch.cat([observation, context.flatten(-2)], dim=-1)
        return observation

    def forward(self, observation: Tensor, context: Tensor | None = None) -> Tensor:
        inputs = self._inputs(observation, context)
        return self.mlp(inputs if self.input_norm is None else self.input_norm(inputs))

    def update_input_norm(self, observation: Tensor, context: Tensor | None = None) -> None:
        """Merges a batch of inputs (``observation [*, o]``, ``context [*, N, m]``) into the input
        normaliser's statistics; nothing without ``normalize_inputs``."""
        if self.input_norm is not None:
            self.input_norm.update(self._inputs(observation, context))


class _GaussianParams(nn.Module):
    """``(observation, context) -> (loc, scale)`` of π's Gaussian before the tanh."""

    def __init__(self, net: ContextConditionedMLP) -> None:
        super().__init__()
        self.net = net
        self.split = NormalParamExtractor()

    def forward(self, observation: Tensor, context: Tensor | None = None) -> tuple[Tensor, Tensor]:
        return self.split(self.net(observation, context))


def _in_keys(context_size: int) -> list[str]:
    return [keys.OBSERVATION, keys.CONTEXT] if context_size else [keys.OBSERVATION]


class TanhNormalActor(ProbabilisticActor):
    """TorchRL's ``ProbabilisticActor`` over a ``TanhNormal(loc, scale, low, high)``, whose call writes
    what TorchRL's writes (``loc``, ``scale``, ``action``, ``action_log_prob``) without building the
    distribution: :mod:`~torchrl_domino.modules.tanh_normal`'s draw under ``ExplorationType.RANDOM``
    (the ``Collector``'s), its deterministic sample under ``DETERMINISTIC`` (the evaluation's, and the
    actor's default), each with TorchRL's log-probability. Everything else (``get_dist`` for the losses,
    the other exploration types, an output tensordict) is TorchRL's own.

    Why not TorchRL's forward: building the ``TanhNormal`` each call (bound checks, an
    ``Independent(Normal)``, a chain of torch ``Transform`` objects, scoring through them) was ~40% of a
    Pendulum collection step; the values are the same (``tests/test_tanh_normal.py``: the same draw under
    a seed, log-probabilities within float rounding).
    """

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)
        distribution_kwargs = self.module[-1].distribution_kwargs
        low = torch.as_tensor(distribution_kwargs.get("low", -1.0), dtype=torch.float32)
        high = torch.as_tensor(distribution_kwargs.get("high", 1.0), dtype=torch.float32)
        self._bounds = TanhBounds(low, high)

    def forward(self, *args: object, **kwargs: object) -> TensorDictBase:
        explore = exploration_type() or self.module[-1].default_interaction_type
        written = explore in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC)
        if kwargs or len(args) != 1 or not isinstance(args[0], TensorDictBase) or not written:
            return super().forward(*args, **kwargs)
        tensordict = args[0]
        params, sampler = self.module[0], self.module[-1]
        tensordict = params(tensordict)
        loc, scale = (tensordict.get(key) for key in sampler.in_keys)
        bounds = self._bounds = self._bounds.to(loc)  # moved once, with the module's first call there
        if explore is ExplorationType.RANDOM:
            action, log_prob = tanh_normal_draw(loc, scale, bounds)
        else:
            action = tanh_normal_deterministic(loc, bounds)
            log_prob = tanh_normal_log_prob_bounded(action, loc, scale, bounds)
        action_key, log_prob_key = sampler.out_keys
        return tensordict.set(action_key, action).set(log_prob_key, log_prob)


def make_actor(
    obs_dim: int,
    context_size: int,
    action_spec: TensorSpec,
    hidden_sizes: Sequence[int] = (64, 64),
    activation: type[nn.Module] = nn.Tanh,
    normalize_inputs: bool = False,
) -> TanhNormalActor:
    """π(a | s, c): a TanhNormal within ``action_spec``'s bounds (a :class:`TanhNormalActor`); writes
    ``loc``, ``scale``, ``action`` and ``action_log_prob`` (``activation``: PPO's tanh; PEARL's SAC uses
    ReLU; ``normalize_inputs``: see :class:`ContextConditionedMLP`)."""
    act_dim = action_spec.shape[-1]
    mlp = ContextConditionedMLP(
        obs_dim, context_size, 2 * act_dim, hidden_sizes, activation, normalize_inputs
    )
    net = _GaussianParams(mlp)
    module = TensorDictModule(net, in_keys=_in_keys(context_size), out_keys=["loc", "scale"])
    return TanhNormalActor(
        module,
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=True,
    )


def make_critic(
    obs_dim: int, context_size: int, hidden_sizes: Sequence[int] = (64, 64), normalize_inputs: bool = False
) -> ValueOperator:
    """V(s, c): writes ``state_value`` (``normalize_inputs``: see :class:`ContextConditionedMLP`)."""
    mlp = ContextConditionedMLP(obs_dim, context_size, 1, hidden_sizes, normalize_inputs=normalize_inputs)
    return ValueOperator(mlp, in_keys=_in_keys(context_size))


def update_input_norms(module: nn.Module, batch: TensorDictBase) -> None:
    """Merges ``batch``'s observations (and contexts) into the input normaliser of every
    :class:`ContextConditionedMLP` inside ``module`` (an actor, a critic, a loss holding both)."""
    for mlp in module.modules():
        if isinstance(mlp, ContextConditionedMLP):
            context = batch.get(keys.CONTEXT) if mlp.context_size else None
            mlp.update_input_norm(batch.get(keys.OBSERVATION), context)
