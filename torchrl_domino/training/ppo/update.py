"""The parts of a PPO update (:class:`~torchrl_domino.training.PPOTrainer`): its minibatches, drawn without
replacement from a replay buffer of the update's frames as TorchRL's sota PPO draws them, its checked and
clipped Adam step, what its collection logs, and its last step cut at a resume point."""

from __future__ import annotations

import math
from collections.abc import Iterator

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer
from torchrl.objectives.common import AUTO_LOSS_MASK_KEYS

from torchrl_domino.training.context_updater import NonFiniteLossError


def minibatch_buffer(frames: int, minibatches: int, generator: torch.Generator) -> TensorDictReplayBuffer:
    """A buffer of one update's ``frames`` that samples ``minibatches`` minibatches a pass without
    replacement (the last one smaller when ``minibatches`` does not divide ``frames``), its permutations
    drawn from ``generator``."""
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(frames),
        sampler=SamplerWithoutReplacement(),
        batch_size=math.ceil(frames / minibatches),
        generator=generator,
    )


def minibatch_passes(
    buffer: TensorDictReplayBuffer, data: TensorDictBase, epochs: int
) -> Iterator[TensorDictBase]:
    """``epochs`` passes over ``data`` ``[N]`` in ``buffer``'s minibatches, every frame once a pass
    (``buffer`` samples without replacement). The buffer is emptied first, so its sampler keeps no
    permutation from an earlier update: its generator is all the state the draw depends on."""
    buffer.empty()
    buffer.extend(data)
    for _ in range(epochs):
        yield from buffer


def loss_inputs(loss_module: torch.nn.Module, data: TensorDictBase) -> TensorDictBase:
    """The entries of ``data`` a PPO loss reads once the advantage is in: its actor's, critic's and
    distribution's inputs, the action and its log-probability, the advantage, the value target and
    value, and any validity mask TorchRL's reduction reads. The minibatches index every entry they
    hold, and a collected batch holds three times these (the history, the ``next`` step...): the
    update's replay buffer holds these only."""
    keys = loss_module.tensor_keys
    wanted = {key for key in loss_module.in_keys if not (isinstance(key, tuple) and key[0] == "next")}
    wanted |= {keys.action, keys.sample_log_prob, keys.advantage, keys.value_target, keys.value}
    wanted |= set(AUTO_LOSS_MASK_KEYS)
    return data.select(*(key for key in wanted if data.get(key, None) is not None))


def collection_scalars(batch: TensorDictBase) -> dict[str, float]:
    """The returns of the episodes that ended in ``batch`` (before a resume point cuts any) and its mean
    reward per step."""
    scalars = {}
    done = batch["next", "done"]
    if bool(done.any()):
        scalars["collect/episode_return"] = float(batch["next", "episode_reward"][done].mean())
    scalars["collect/reward_per_step"] = float(batch["next", "reward"].mean())
    return scalars


def explained_variance(batch: TensorDictBase) -> float:
    """1 − Var[target − V] / Var[target] over ``batch``'s ``value_target`` and ``state_value`` (after GAE):
    1 when the critic predicts the returns, 0 when it does no better than their mean (NaN: constant
    targets)."""
    target = batch["value_target"].flatten()
    residual = target - batch["state_value"].flatten()
    return float(1.0 - residual.var() / target.var())


def mark_last_step_truncated(batch: TensorDictBase) -> None:
    """Marks the last step ``[..., T-1]`` of every env in ``batch`` ``[W, T]`` truncated (done, not
    terminated): GAE bootstraps from V(s') there and the episode ends with the batch."""
    for key in (("next", "truncated"), ("next", "done")):
        batch.get(key)[..., -1, :] = True


def checked_step(
    optimizer: torch.optim.Optimizer, loss: torch.Tensor, max_grad_norm: float | None, where: str
) -> None:
    """One step of ``optimizer`` on ``loss``, its parameters' gradients clipped to norm ``max_grad_norm``
    (``None``: not clipped). A NaN or inf ``loss`` raises :class:`NonFiniteLossError` ("the PPO loss
    became nan ``where``") before anything changes."""
    if not bool(torch.isfinite(loss)):
        raise NonFiniteLossError(f"the PPO loss became {float(loss.detach())} {where}")
    optimizer.zero_grad()
    loss.backward()
    if max_grad_norm is not None:
        parameters = [p for group in optimizer.param_groups for p in group["params"]]
        torch.nn.utils.clip_grad_norm_(parameters, max_grad_norm)
    optimizer.step()
