"""Held-out episodes of a loaded run, and what is read off them: contexts per step, scores per setting.

One batched rollout covers every episode (one env per episode, each fixed to its setting, as the run's
evaluation does), seeded apart from the run's own evaluation, so the initial states are new. Only each
env's first episode counts.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn

from torchrl_domino import keys
from torchrl_domino.analysis.loading import AnalysisError, LoadedRun
from torchrl_domino.modules import encode_context
from torchrl_domino.training.envs import evaluation_settings
from torchrl_domino.training.evaluation import prediction_errors, rollout_first_episodes
from torchrl_domino.utils.checks import check_positive_ints

SPLITS = ("train", "test")
SEED_OFFSET = 2_000_029  # the run's evaluation seeds its envs with seed + 1_000_003: other initial states


def choose_settings(
    space, train_settings: int | None, test_settings: int | None
) -> dict[str, list[dict[str, float]]]:
    """``train_settings`` train and ``test_settings`` test settings (``None``: all), spread evenly over
    each split's grid as the run's evaluation picks them (deterministic)."""
    return {
        "train": evaluation_settings(space, "train", train_settings),
        "test": evaluation_settings(space, "test", test_settings),
    }


@dataclass(frozen=True)
class Episodes:
    """Episodes collected in fixed settings: ``rollout`` ``[B, T]``, ``valid`` ``[B, T]`` (each env's
    first episode), and per env its split and setting."""

    rollout: TensorDictBase
    valid: Tensor
    splits: tuple[str, ...]
    settings: tuple[dict[str, float], ...]


def collect_episodes(
    run: LoadedRun,
    settings: Mapping[str, Sequence[Mapping[str, float]]],
    episodes_per_setting: int,
    seed: int = 0,
    policy: str = "run",
    progress: bool = True,
) -> Episodes:
    """``episodes_per_setting`` episodes of ``run.env_factory.episode_len`` steps in every setting of
    ``settings`` (``{"train": [...], "test": [...]}``), all in one batched rollout of ``policy``
    (``"run"``: the run's own planner or actor; ``"random"``), with a tqdm bar over the steps."""
    check_positive_ints(error=AnalysisError, episodes_per_setting=episodes_per_setting)
    rows = [
        (split, dict(s))
        for split in SPLITS
        for s in settings.get(split, ())
        for _ in range(episodes_per_setting)
    ]
    if not rows:
        raise AnalysisError("no settings to collect episodes in")
    env = run.evaluation_env([setting for _, setting in rows])
    try:
        env.set_seed(seed + SEED_OFFSET)
        with run.acting(policy, env, seed) as actor:
            rollout, valid = rollout_first_episodes(
                env,
                actor,
                run.env_factory.episode_len,
                progress=progress,
                description=f"collecting {len(rows)} episodes ({policy} policy)",
            )
    finally:
        if not env.is_closed:
            env.close()
    return Episodes(rollout, valid, tuple(s for s, _ in rows), tuple(s for _, s in rows))


@dataclass(frozen=True)
class ContextPoints:
    """Contexts of steps with a full history (every ``stride``-th step): ``contexts`` ``[M, N, m]``
    (N heads of size m, ``context[..., i, :]`` is head c_i), the true ``confounders`` ``[M, n]``, each
    point's ``setting_ids`` ``[M]``, ``episode`` index ``[M]`` and ``is_test`` ``[M]`` (test setting)."""

    contexts: Tensor
    confounders: Tensor
    setting_ids: Tensor
    episode: Tensor
    is_test: Tensor

    @property
    def num_heads(self) -> int:
        return int(self.contexts.shape[1])


@torch.no_grad()
def context_points(encoder: nn.Module, episodes: Episodes, stride: int = 5) -> ContextPoints:
    """The context g_φ gives at every ``stride``-th step whose history is full (no pre-episode slot),
    inside each env's first episode: what the planner or the policy conditions on there."""
    check_positive_ints(error=AnalysisError, stride=stride)
    rollout = episodes.rollout
    batch, steps = rollout.shape[:2]
    time = torch.arange(steps).expand(batch, steps)
    chosen = rollout[keys.HISTORY_MASK].all(-1) & episodes.valid & (time % stride == 0)
    rows = rollout[chosen]
    episode = torch.arange(batch)[:, None].expand(batch, steps)[chosen]
    is_test = torch.tensor([split == "test" for split in episodes.splits])[episode]
    return ContextPoints(
        contexts=encode_context(encoder, rows).float(),
        confounders=rows[keys.CONFOUNDERS].float(),
        setting_ids=rows[keys.SETTING_ID].reshape(-1),
        episode=episode,
        is_test=is_test,
    )


@dataclass(frozen=True)
class SettingScore:
    """One setting's means over its episodes: return, one-step and ``horizon``-step prediction MSE (in
    observation units, as the run's evaluation reports them; NaN without a model)."""

    split: str
    setting_id: int
    confounders: dict[str, float]
    episodes: int
    episode_return: float
    one_step_mse: float
    multi_step_mse: float


@torch.no_grad()
def setting_scores(run: LoadedRun, episodes: Episodes) -> list[SettingScore]:
    """Per setting (in collection order), the mean return and prediction errors over its episodes.

    The errors are :func:`~torchrl_domino.training.evaluation.prediction_errors`, the function the run's
    own evaluation uses, with the same head choice and horizon (``algo.prediction_horizon``).
    """
    rollout, valid = episodes.rollout, episodes.valid
    returns = (rollout["next", "reward"].squeeze(-1) * valid).sum(-1)
    if run.dynamics is not None:
        one_step, multi_step = prediction_errors(
            run.dynamics,
            run.context_encoder,
            rollout,
            valid,
            run.prediction_horizon,
            run.head_selector,
        )
    else:
        one_step = multi_step = torch.full_like(returns, float("nan"))
    setting_ids = rollout[keys.SETTING_ID][:, 0].reshape(-1)
    scores = []
    for setting_id in dict.fromkeys(setting_ids.tolist()):
        chosen = setting_ids == setting_id
        first = int(chosen.nonzero()[0])
        scores.append(
            SettingScore(
                split=episodes.splits[first],
                setting_id=int(setting_id),
                confounders=dict(episodes.settings[first]),
                episodes=int(chosen.sum()),
                episode_return=float(returns[chosen].mean()),
                one_step_mse=float(one_step[chosen].mean()),
                multi_step_mse=float(multi_step[chosen].mean()),
            )
        )
    return scores
