"""Evaluation on fixed settings: return, and one-step / multi-step prediction error of the model.

One batched rollout covers every evaluated setting at once (one copy of a vector env per setting, see
:meth:`~torchrl_domino.training.envs.DominoEnvFactory.evaluation_env`), so the planner or the policy
acts on all of them in each call. Only the first episode of each env counts: steps after its first
``done`` are masked out.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torchrl.envs import EnvBase
from torchrl.envs.utils import RandomPolicy
from tqdm import tqdm

from torchrl_domino import keys
from torchrl_domino.modules import ContextEncoder, encode_context
from torchrl_domino.planners.rollout import pick_heads

HeadSelector = Callable[[Tensor, Tensor, Tensor | None], Tensor]


@dataclass(frozen=True)
class SettingResult:
    """One evaluated setting: its split, confounder values, return and prediction errors (MSE in
    observation units, averaged over the observation's dimensions)."""

    split: str
    setting_id: int
    confounders: dict[str, float]
    episode_return: float
    episode_len: int
    one_step_mse: float
    multi_step_mse: float

    def as_dict(self) -> dict:
        return asdict(self)


def first_episode_mask(done: Tensor) -> Tensor:
    """``[B, T]`` bool: the steps up to and including each env's first ``done`` (``done`` is ``[B, T]``)."""
    done = done.long()
    return (done.cumsum(-1) - done) == 0


@torch.no_grad()
def prediction_errors(
    dynamics,
    context_encoder: ContextEncoder | None,
    rollout: TensorDictBase,
    valid: Tensor,
    horizon: int,
    head_selector: HeadSelector | None = None,
) -> tuple[Tensor, Tensor]:
    """One-step and ``horizon``-step MSE per env ``[B]`` of the model on a real rollout ``[B, T]``.

    The context (and the head, when ``head_selector`` is given) at step t comes from ``history`` at t,
    as the planner would see it. The ``horizon``-step prediction starts from the real ``s_t``, feeds back
    its own predictions with the real actions ``a_t … a_{t+horizon−1}``, and keeps c_t fixed.
    """
    obs, action = rollout[keys.OBSERVATION], rollout[keys.ACTION]
    next_obs = rollout["next", keys.OBSERVATION]
    history, mask = rollout[keys.HISTORY], rollout[keys.HISTORY_MASK]
    batch, steps = obs.shape[:2]
    context = encode_context(context_encoder, rollout) if context_encoder is not None else None
    heads = None
    if head_selector is not None:
        flat_context = context.flatten(0, 1) if context is not None else None
        heads = head_selector(history.flatten(0, 1), mask.flatten(0, 1), flat_context).view(batch, steps)

    def step(state: Tensor, act: Tensor, ctx: Tensor | None, head: Tensor | None) -> Tensor:
        delta, _ = dynamics.predict_delta(state, act, ctx)
        return state + pick_heads(delta, head)  # the members' mean, the chosen head

    one_step = (step(obs, action, context, heads) - next_obs).pow(2).mean(-1)  # [B, T]
    one_step = (one_step * valid).sum(-1) / valid.sum(-1).clamp_min(1)

    starts = steps - horizon + 1
    if starts < 1:
        return one_step, torch.full_like(one_step, float("nan"))
    state = obs[:, :starts]
    ctx = context[:, :starts] if context is not None else None
    head = heads[:, :starts] if heads is not None else None
    for offset in range(horizon):
        state = step(state, action[:, offset : offset + starts], ctx, head)
    multi = (state - next_obs[:, horizon - 1 :]).pow(2).mean(-1)  # [B, starts]
    multi_valid = valid[:, horizon - 1 :]  # the window's last step is still in the first episode
    multi = (multi * multi_valid).sum(-1) / multi_valid.sum(-1).clamp_min(1)
    return one_step, multi


@torch.no_grad()
def rollout_first_episodes(
    env: EnvBase,
    policy: Callable[[TensorDictBase], TensorDictBase] | None,
    episode_len: int,
    progress: bool = True,
    description: str = "evaluating",
) -> tuple[TensorDictBase, Tensor]:
    """One batched rollout of ``policy`` (``None``: random actions) in every env of ``env``, for
    ``episode_len`` steps or until every env has ended its first episode, with a tqdm bar over the
    steps: the rollout ``[B, T]`` and the mask ``[B, T]`` of each env's first episode.

    An env that ends early is reset (``step_and_maybe_reset``) and plays on, masked out. Why not
    ``env.rollout(break_when_all_done=True)``: it would step only the unfinished envs, through a
    ``"_step"`` mask that a gymnasium vector env cannot honour (it steps all its copies, and refuses to
    step one that ended without a reset).
    """
    if policy is None:
        policy = RandomPolicy(env.action_spec)
    batch = env.batch_size
    ended = torch.zeros(batch, dtype=torch.bool, device=env.device)
    steps = []
    tensordict = env.reset()
    with tqdm(total=episode_len, desc=description, leave=False, disable=not progress) as bar:
        for _ in range(episode_len):
            tensordict.update(policy(tensordict))
            step, tensordict = env.step_and_maybe_reset(tensordict)
            steps.append(step)
            bar.update(1)
            ended |= step["next", "done"].reshape(batch)
            if ended.all():
                break
    rollout = torch.stack(steps, dim=len(batch))
    return rollout, first_episode_mask(rollout["next", "done"].squeeze(-1))


@torch.no_grad()
def evaluate_settings(
    env: EnvBase,
    policy: Callable[[TensorDictBase], TensorDictBase],
    split_of: Sequence[str],
    confounder_names: Sequence[str],
    episode_len: int,
    dynamics,
    context_encoder: ContextEncoder | None,
    prediction_horizon: int,
    head_selector: HeadSelector | None = None,
    progress: bool = True,
    description: str = "evaluating",
) -> list[SettingResult]:
    """Rolls ``policy`` for one episode in each env of the batched ``env`` and scores every setting.

    ``split_of[b]`` names env b's split (``"train"`` or ``"test"``) for the result rows;
    ``confounder_names`` name the entries of the ``confounders`` key. Without ``dynamics`` (a model-free
    policy) the prediction errors are NaN.
    """
    rollout, valid = rollout_first_episodes(env, policy, episode_len, progress, description)
    returns = (rollout["next", "reward"].squeeze(-1) * valid).sum(-1)
    if dynamics is not None:
        one_step, multi_step = prediction_errors(
            dynamics, context_encoder, rollout, valid, prediction_horizon, head_selector
        )
    else:  # a model-free policy: there is no model to score
        one_step = multi_step = torch.full_like(returns, float("nan"))
    confounders = rollout[keys.CONFOUNDERS][:, 0]
    setting_ids = rollout[keys.SETTING_ID][:, 0].reshape(-1)
    results = []
    for b in range(returns.shape[0]):
        results.append(
            SettingResult(
                split=split_of[b],
                setting_id=int(setting_ids[b]),
                confounders=dict(zip(confounder_names, confounders[b].tolist(), strict=True)),
                episode_return=float(returns[b]),
                episode_len=int(valid[b].sum()),
                one_step_mse=float(one_step[b]),
                multi_step_mse=float(multi_step[b]),
            )
        )
    return results
