"""How much of the confounders does a learned context hold? Linear probes on contexts.

A probe is a ridge regression from a context (one head, or all heads flattened) to the true
confounders, fitted on the contexts of training episodes and scored (R², per confounder) on held-out
episodes. It is how the learning test checks that the encoder learned something, and how
``benchmarks/disentanglement.py`` measures which head tracks which confounder (the paper's claim that
each disentangled context vector follows one confounder, Sec. 5.4). ``python -m
torchrl_domino.analysis.analyze`` draws the same per-head matrix for a trained run, scored on settings
the probe never saw (:func:`leave_one_group_out_r2`).

The helpers also cover the experiment around the probe: collect random-action episodes through the
project's own pipeline (``GymEnv`` + ``ConfounderSampler``, a TorchRL ``Collector``, a replay buffer),
and train a preset's encoder and dynamics on ``ContextBatchSampler`` batches.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn
from torchrl.collectors import Collector
from torchrl.envs import Compose, DoubleToFloat, GymEnv, TransformedEnv
from torchrl.envs.utils import RandomPolicy
from tqdm import tqdm

from torchrl_domino import keys
from torchrl_domino.data import ContextBatchSampler, replay_buffer_of
from torchrl_domino.modules import ContextEncoder, encode_context
from torchrl_domino.objectives import ContextModel, build_context_model
from torchrl_domino.training import ContextModelUpdater, fit_normalizers
from torchrl_domino.training.collection import schedule_collection
from torchrl_domino.transforms import ConfounderSampler, rebuild_history


def collect_random_episodes(
    env_id: str,
    num_episodes: int,
    episode_len: int,
    split: str = "train",
    seed: int = 0,
    episodes_per_setting: int | None = None,
) -> TensorDictBase:
    """``num_episodes`` random-action episodes as one flat ``[num_episodes · episode_len]`` tensordict
    (float32 observations).

    Collected with a TorchRL ``Collector`` over ``GymEnv`` + ``ConfounderSampler(split)``; the steps
    carry ``setting_id``, ``confounders`` and ``("collector", "traj_ids")``. Settings are drawn
    uniformly at random per episode, or, with ``episodes_per_setting``, without replacement with that
    many episodes each (:func:`~torchrl_domino.transforms.draw_schedule`, as the recipes collect).
    """
    sampler = ConfounderSampler(split=split)
    # float32 as the recipes' envs give it: MuJoCo observations are float64, the models float32
    env = TransformedEnv(GymEnv(env_id, max_episode_steps=episode_len), Compose(sampler, DoubleToFloat()))
    env.set_seed(seed)
    if episodes_per_setting is not None:
        schedule_collection(env, sampler.confounder_space, num_episodes, episodes_per_setting, seed, split)
    torch.manual_seed(seed)
    frames = num_episodes * episode_len
    collector = Collector(env, RandomPolicy(env.action_spec), frames_per_batch=frames, total_frames=frames)
    data = next(iter(collector)).reshape(-1)
    collector.shutdown()
    return data


def context_sampler(
    model: ContextModel,
    data: TensorDictBase,
    history_len: int,
    num_negatives: int,
    batch_size: int,
    seed: int,
    **options,
) -> ContextBatchSampler:
    """The batch sampler ``model``'s loss reads, over flat stored steps ``data`` ``[S]``: the draws its
    terms need (``DominoLoss.sampler_options``), short trajectories dropped; ``options`` go to
    :class:`~torchrl_domino.data.ContextBatchSampler` (e.g. ``min_history``, ``future_len``)."""
    return ContextBatchSampler(
        replay_buffer_of(data),
        history_len=history_len,
        num_negatives=num_negatives,
        batch_size=batch_size,
        generator=torch.Generator().manual_seed(seed),
        drop_short_trajectories=True,
        **model.loss.sampler_options,
        **options,
    )


def train_context_model(
    model: ContextModel,
    sampler: ContextBatchSampler,
    steps: int,
    lr: float = 1e-3,
    progress: bool = True,
) -> dict[str, float]:
    """``steps`` updates of :class:`~torchrl_domino.training.ContextModelUpdater` (Algorithm 1's
    alternation, what the recipes run); returns the mean of each logged value over the last 10%."""
    updater = ContextModelUpdater(model, lr)
    tail = max(steps // 10, 1)
    sums: dict[str, float] = {}
    for step in tqdm(range(steps), desc=f"training {model.preset.name}", disable=not progress):
        values = updater.step(sampler.sample(), where=f"step {step}")
        if step >= steps - tail:
            for name, value in values.items():
                sums[name] = sums.get(name, 0.0) + value / tail
    return sums


@torch.no_grad()
def episode_contexts(
    encoder: ContextEncoder, data: TensorDictBase, history_len: int, stride: int = 5
) -> tuple[Tensor, Tensor, Tensor]:
    """Contexts ``[M, N, m]`` of full histories every ``stride`` steps, their confounders ``[M, n]``
    and trajectory ids ``[M]``, from flat stored steps ``data`` ``[S]``."""
    history, mask = rebuild_history(data, history_len)
    chosen = mask.all(-1) & (torch.arange(data.shape[0]) % stride == 0)
    rows = data[chosen].set(keys.HISTORY, history[chosen]).set(keys.HISTORY_MASK, mask[chosen])
    return encode_context(encoder, rows), rows[keys.CONFOUNDERS], rows[keys.TRAJ_IDS]


def mlp_predict(train_x: Tensor, train_y: Tensor, test_x: Tensor, categorical: bool, seed: int = 0) -> Tensor:
    """A 64-64 MLP probe fitted on ``train_x [M, d] -> train_y [M]`` (standardised features), at ``test_x``:
    predicted targets ``[M_test]`` (regression) or classes (``categorical``)."""
    torch.manual_seed(seed)
    mean, std = train_x.mean(0), train_x.std(0).clamp_min(1e-6)
    train_x, test_x = (train_x - mean) / std, (test_x - mean) / std
    if categorical:
        classes, labels = train_y.unique(return_inverse=True)
        out = classes.numel()
    else:
        y_mean, y_std = train_y.mean(), train_y.std().clamp_min(1e-6)
        labels, out = (train_y - y_mean) / y_std, 1
    net = nn.Sequential(
        nn.Linear(train_x.shape[1], 64), nn.ReLU(), nn.Linear(64, 64), nn.ReLU(), nn.Linear(64, out)
    )
    optimizer = torch.optim.Adam(net.parameters(), lr=3e-3, weight_decay=1e-4)
    for _ in range(400):
        prediction = net(train_x)
        if categorical:
            loss = nn.functional.cross_entropy(prediction, labels)
        else:
            loss = (prediction.squeeze(-1) - labels).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        prediction = net(test_x)
    return classes[prediction.argmax(-1)] if categorical else prediction.squeeze(-1) * y_std + y_mean


def with_history(data: TensorDictBase, history_len: int) -> TensorDictBase:
    """Flat stored steps ``data`` ``[S]`` with the history each step had (``rebuild_history``)."""
    history, mask = rebuild_history(data, history_len)
    return data.clone(False).set(keys.HISTORY, history).set(keys.HISTORY_MASK, mask)


def train_supervised_encoder(
    encoder: ContextEncoder, data: TensorDictBase, steps: int, seed: int, history_len: int
) -> dict[str, float]:
    """``steps`` Adam steps of the encoder alone, its context ``[B, N·m]`` regressed on the standardised
    true confounders (the supervised reference of the identifiability benchmark); the last loss."""
    full = with_history(data, history_len)
    target = full[keys.CONFOUNDERS].float()
    mean, std = target.mean(0), target.std(0).clamp_min(1e-6)
    optimizer = torch.optim.Adam(encoder.parameters(), lr=1e-3)
    generator = torch.Generator().manual_seed(seed)
    loss = torch.zeros(())
    for _ in range(steps):
        rows = torch.randint(0, full.shape[0], (128,), generator=generator)
        predicted = encoder.module(full[keys.HISTORY][rows], full[keys.HISTORY_MASK][rows]).flatten(1)
        loss = (predicted - (target[rows] - mean) / std).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return {"loss_supervised": float(loss.detach())}


def ridge_predict(train_x: Tensor, train_y: Tensor, test_x: Tensor, ridge: float = 1.0) -> Tensor:
    """Predictions ``[M_test, n]`` of a ridge regression from ``train_x`` ``[M, d]`` to ``train_y``
    ``[M, n]``, at ``test_x``.

    Features are standardised with the training statistics; the intercept is not penalised.
    """
    mean, std = train_x.mean(0), train_x.std(0).clamp_min(1e-6)
    train_x, test_x = (train_x - mean) / std, (test_x - mean) / std
    target_mean = train_y.mean(0)
    gram = train_x.T @ train_x + ridge * torch.eye(train_x.shape[1], dtype=train_x.dtype)
    weights = torch.linalg.solve(gram, train_x.T @ (train_y - target_mean))
    return test_x @ weights + target_mean


def r2_scores(predicted: Tensor, target: Tensor) -> Tensor:
    """R² per target ``[n]`` of ``predicted`` against ``target`` (both ``[M, n]``); NaN where the target
    does not vary (R² is undefined there)."""
    total = (target - target.mean(0)).pow(2).sum(0)
    r2 = 1 - (predicted - target).pow(2).sum(0) / total
    return torch.where(total > 0, r2, torch.full_like(r2, float("nan")))


def ridge_r2(
    train_x: Tensor,
    train_y: Tensor,
    test_x: Tensor,
    test_y: Tensor,
    ridge: float = 1.0,
) -> Tensor:
    """R² per target ``[n]`` of a ridge regression fitted on ``train`` and scored on ``test``
    (:func:`ridge_predict`, then :func:`r2_scores`)."""
    return r2_scores(ridge_predict(train_x, train_y, test_x, ridge), test_y)


def per_head_r2(
    train_c: Tensor, train_y: Tensor, test_c: Tensor, test_y: Tensor, ridge: float = 1.0
) -> Tensor:
    """The head × confounder matrix ``[N, n]``: R² of a ridge probe from each head alone
    (``train_c[:, i]`` of contexts ``[M, N, m]``) to every confounder."""
    return torch.stack(
        [ridge_r2(train_c[:, i], train_y, test_c[:, i], test_y, ridge) for i in range(train_c.shape[1])]
    )


def leave_one_group_out_r2(x: Tensor, y: Tensor, groups: Tensor, ridge: float = 1.0) -> Tensor:
    """R² per target ``[n]`` of ridge probes scored on groups they never saw.

    For each group (e.g. a setting id) a probe is fitted on the rows ``x`` ``[M, d]`` / ``y`` ``[M, n]``
    of every other group and predicts that group's rows; R² is computed on all predictions together.
    Unlike a split by episodes, a probe cannot score well by telling the groups apart: it must map
    the features to the targets in a way that carries over to a new setting. NaN with fewer than two
    groups.
    """
    values = groups.unique()
    if values.numel() < 2:
        return torch.full((y.shape[1],), float("nan"), dtype=y.dtype)
    predicted = torch.empty_like(y)
    for value in values:
        held_out = groups == value
        predicted[held_out] = ridge_predict(x[~held_out], y[~held_out], x[held_out], ridge)
    return r2_scores(predicted, y)


@dataclass(frozen=True)
class ProbeResult:
    """R² per confounder, for all heads together and for each head alone (``[N, n]``)."""

    names: tuple[str, ...]
    all_heads: Tensor
    per_head: Tensor


def probe_contexts(
    encoder: ContextEncoder,
    train_data: TensorDictBase,
    test_data: TensorDictBase,
    names: tuple[str, ...],
    history_len: int,
    ridge: float = 1.0,
) -> ProbeResult:
    """Fits probes on ``train_data``'s contexts and scores them on ``test_data``'s episodes."""
    train_c, train_y, _ = episode_contexts(encoder, train_data, history_len)
    test_c, test_y, _ = episode_contexts(encoder, test_data, history_len)
    all_heads = ridge_r2(train_c.flatten(1), train_y, test_c.flatten(1), test_y, ridge)
    return ProbeResult(names, all_heads, per_head_r2(train_c, train_y, test_c, test_y, ridge))


@dataclass(frozen=True)
class ProbeExperiment:
    """A preset trained on ``train_data`` and probed on held-out episodes, before and after."""

    untrained: ProbeResult
    trained: ProbeResult
    last_losses: dict[str, float]


def train_and_probe(
    train_data: TensorDictBase,
    test_data: TensorDictBase,
    names: tuple[str, ...],
    obs_dim: int,
    act_dim: int,
    steps: int,
    preset: str = "domino",
    history_len: int = 10,
    batch_size: int = 128,
    num_negatives: int = 7,
    seed: int = 0,
    progress: bool = True,
    lr: float = 1e-3,
    sampler_kwargs: dict | None = None,
    **model_kwargs,
) -> ProbeExperiment:
    """Builds ``preset``, probes its untrained encoder, trains ``steps`` steps, probes again.

    ``model_kwargs`` go to :func:`~torchrl_domino.objectives.build_context_model` (e.g.
    ``cross_estimator``); ``sampler_kwargs`` to the batch sampler (e.g. ``min_history``).
    """
    torch.manual_seed(seed)
    model = build_context_model(preset, obs_dim, act_dim, len(names), history_len, **model_kwargs)
    fit_normalizers(model, train_data, history_len)
    untrained = probe_contexts(model.context_encoder, train_data, test_data, names, history_len)
    sampler = context_sampler(
        model, train_data, history_len, num_negatives, batch_size, seed, **(sampler_kwargs or {})
    )
    losses = train_context_model(model, sampler, steps, lr=lr, progress=progress)
    trained = probe_contexts(model.context_encoder, train_data, test_data, names, history_len)
    return ProbeExperiment(untrained, trained, losses)
