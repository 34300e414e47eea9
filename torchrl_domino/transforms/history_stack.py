"""HistoryStack: the past-transition history of DOMINO's context encoder, written during env steps.

DOMINO (NeurIPS 2022) infers the context from the recent past of the current episode: the
trajectory segment ``τ_t = {s_l, a_l} for l = t−H..t−1`` with ``H_past = 10`` (Appendix D.1).
Each element fed to the encoder is one transition ``(s_l, a_l, s_{l+1} − s_l)``: the state
change is where confounders such as mass or damping show.

Two ways to get the same tensor:

* :class:`HistoryStack` writes it during env steps (cheap, for acting);
* :func:`~torchrl_domino.transforms.history_rebuild.rebuild_history` recomputes it from stored
  trajectories (for training, so that the ``H``-fold stacked tensor need not be stored in a replay
  buffer).

Both give bit-identical results; the tests check it. The slot layout itself (and the rule that
masks the slots before an episode's start) lives in :mod:`torchrl_domino.transitions`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor
from torchrl.data import Categorical, Composite, TensorSpec, Unbounded
from torchrl.envs import Transform

from torchrl_domino.keys import ACTION, HISTORY, HISTORY_MASK, OBSERVATION
from torchrl_domino.transforms.history_ops import append_transition_numpy, flatten_event
from torchrl_domino.transitions import transition_dim, transition_parts
from torchrl_domino.utils.checks import check_positive_ints

__all__ = ["HistoryStack"]

_RESET_KEY = "_reset"
_CASTS: dict[torch.dtype, Callable[[Tensor], Tensor]] = {
    torch.float64: Tensor.double,
    torch.float32: Tensor.float,
    torch.float16: Tensor.half,
    torch.bfloat16: Tensor.bfloat16,
}


class HistoryStack(Transform):
    """Stacks the last ``H`` transitions ``(s_k, a_k, s_{k+1} − s_k)`` of the current episode.

    Paper mapping (DOMINO, NeurIPS 2022, Appendix D.1): the context encoder reads the past
    trajectory segment ``τ_t = {s_l, a_l} for l = t−H..t−1`` with ``H = H_past = 10``; each
    element here is ``(s_l, a_l, s_{l+1} − s_l)``, i.e. the pair plus the state change it caused.

    Written entries, at the root tensordict from which the policy picks ``a_t`` (and under
    ``"next"`` after each step, where they are the root entries of ``t + 1``):

    * ``history_key``: ``[*batch, H, D]`` with ``D = 2·obs_dim + act_dim``; slot
      ``j`` holds the transition ``k = t − H + j`` (oldest first, newest last); dtype is that of
      the observation spec (float64 for raw MuJoCo observations). Observation and action event
      dimensions are flattened; a scalar (e.g. categorical) action counts as ``act_dim = 1``.
    * ``mask_key``: ``[*batch, H]`` bool; False for slots before the episode start, which are
      zeros. ``mask.sum(-1) == min(t, H)`` steps into an episode.

    At reset both are zeros / all False. At each step the root history is shifted by one slot
    and the new transition appended. The transform keeps no state of its own (the previous
    history is read from the input tensordict), so it is correct on batched envs, both on top of
    a :class:`~torchrl.envs.SerialEnv` / :class:`~torchrl.envs.ParallelEnv` and inside their
    workers. Like :class:`~torchrl.envs.StepCounter`, the entries are also declared in the state
    spec (so batched envs forward them to workers) and a partial reset (``"_reset"`` True only
    for some envs) zeros only those envs' histories. Only the root ``"_reset"`` entry is read
    (single-agent envs; nested multi-agent reset keys are not handled).

    Why not ``CatFrames``: it concatenates a single key along an existing dim (needs an
    ``UnsqueezeTransform`` first to get ``[H, D]``), it cannot stack the action (it fails on
    ``"action"``), it gives no validity mask (it pads with copies or a constant), and it cannot
    form the state difference ``s_{k+1} − s_k``.

    Memory: the stacked key is stored at the root and under ``"next"`` (``2·H`` times the
    transition size per step). For replay buffers, exclude it and use :func:`rebuild_history`.

    The action is read from the tensordict that reaches the base env, i.e. after all inverse
    transforms; place this transform where the action spec has that shape (the usual case).

    Args:
        history_len: ``H``, the number of past transitions (paper: 10). A positive int.
        observation_key: the state ``s`` (a 1-D or flattened observation).
        action_key: the action ``a``.
        history_key: where the ``[*batch, H, D]`` history is written.
        mask_key: where the ``[*batch, H]`` validity mask is written.

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), HistoryStack(history_len=10))
        >>> td = env.rollout(5)
        >>> td["history"].shape, td["history_mask"].shape
        (torch.Size([5, 10, 7]), torch.Size([5, 10]))
    """

    invertible = False

    def __init__(
        self,
        history_len: int = 10,
        observation_key: NestedKey = OBSERVATION,
        action_key: NestedKey = ACTION,
        history_key: NestedKey = HISTORY,
        mask_key: NestedKey = HISTORY_MASK,
    ) -> None:
        check_positive_ints(history_len=history_len)
        self.history_len = history_len
        self.observation_key = unravel_key(observation_key)
        self.action_key = unravel_key(action_key)
        self.history_key = unravel_key(history_key)
        self.mask_key = unravel_key(mask_key)
        super().__init__(
            in_keys=[self.observation_key, self.action_key],
            out_keys=[self.history_key, self.mask_key],
        )
        # Filled from the specs (see _make_specs); _step never touches specs.
        self._obs_event_ndim: int | None = None
        self._act_event_ndim: int | None = None
        self._feature_dim: int | None = None
        self._cast: Callable[[Tensor], Tensor] | None = None
        self._dtype: torch.dtype | None = None
        self._true_cache: dict[tuple[torch.Size, torch.device], Tensor] = {}

    # ------------------------------------------------------------------ specs

    def _make_specs(
        self, observation_spec: Composite, action_spec: Composite
    ) -> tuple[TensorSpec, TensorSpec]:
        """Builds the history/mask specs and caches the sizes the step and reset need."""
        batch = observation_spec.shape
        try:
            obs_spec = observation_spec[self.observation_key]
        except KeyError:
            raise KeyError(
                f"HistoryStack: observation key {self.observation_key!r} not in the observation "
                f"spec; available: {list(observation_spec.keys(True, True))}"
            ) from None
        try:
            act_spec = action_spec[self.action_key]
        except KeyError:
            raise KeyError(
                f"HistoryStack: action key {self.action_key!r} not in the action spec; "
                f"available: {list(action_spec.keys(True, True))}"
            ) from None
        obs_event = obs_spec.shape[len(batch) :]
        act_event = act_spec.shape[len(batch) :]
        obs_dim = math.prod(obs_event)
        act_dim = math.prod(act_event)  # prod(()) == 1: a scalar action is one feature
        self._obs_event_ndim = len(obs_event)
        self._act_event_ndim = len(act_event)
        self._feature_dim = transition_dim(obs_dim, act_dim)
        self._dtype = obs_spec.dtype
        # Tensor.double() & co. skip the dtype-argument parsing of .to(dtype), a few µs per step.
        self._cast = _CASTS.get(self._dtype, partial(Tensor.to, dtype=self._dtype))
        device = observation_spec.device
        history_spec = Unbounded(
            shape=(*batch, self.history_len, self._feature_dim), dtype=self._dtype, device=device
        )
        mask_spec = Categorical(2, shape=(*batch, self.history_len), dtype=torch.bool, device=device)
        return history_spec, mask_spec

    def _ensure_sizes(self) -> None:
        # Specs are normally built (and sizes cached) before the first reset; this covers a
        # transform whose env specs were never queried, e.g. a fresh copy in a worker.
        parent = self.parent
        if parent is None:
            raise RuntimeError("HistoryStack must be attached to an env (TransformedEnv)")
        self._make_specs(parent.output_spec["full_observation_spec"], parent.input_spec["full_action_spec"])

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        history_spec, mask_spec = self._make_specs(
            observation_spec, self.parent.input_spec["full_action_spec"]
        )
        observation_spec[self.history_key] = history_spec
        observation_spec[self.mask_key] = mask_spec
        return observation_spec

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        # Declared as state too (as StepCounter does) so SerialEnv/ParallelEnv forward the
        # previous history to a worker that holds this transform, and so TransformedEnv._reset
        # passes it to _reset, which then keeps it for envs that are not being reset.
        if input_spec["full_state_spec"] is None:
            input_spec["full_state_spec"] = Composite(shape=input_spec.shape, device=input_spec.device)
        history_spec, mask_spec = self._make_specs(
            self.parent.output_spec["full_observation_spec"], input_spec["full_action_spec"]
        )
        input_spec["full_state_spec"][self.history_key] = history_spec
        input_spec["full_state_spec"][self.mask_key] = mask_spec
        return input_spec

    # ------------------------------------------------------------------ env hooks

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if self._feature_dim is None:
            self._ensure_sizes()
        batch = tensordict_reset.batch_size
        device = tensordict_reset.device
        history = torch.zeros((*batch, self.history_len, self._feature_dim), dtype=self._dtype, device=device)
        mask = torch.zeros((*batch, self.history_len), dtype=torch.bool, device=device)
        reset = tensordict.get(_RESET_KEY, None)
        if reset is not None and not reset.all():
            # Partial reset (as in StepCounter._reset): envs not being reset keep their history
            # when the caller passed it. When it did not (EnvBase.maybe_reset passes only
            # "_reset"), EnvBase._update_during_reset restores those envs from its own input.
            old_history = tensordict.get(self.history_key, None)
            old_mask = tensordict.get(self.mask_key, None)
            if old_history is not None and old_mask is not None:
                keep = ~reset.reshape(*batch, -1).any(-1)
                history = torch.where(keep[..., None, None], old_history, history)
                mask = torch.where(keep[..., None], old_mask, mask)
        tensordict_reset.set(self.history_key, history)
        tensordict_reset.set(self.mask_key, mask)
        return tensordict_reset

    def _reset_on_native_autoreset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        # Envs that auto-reset inside step: the "_reset" mask and the old history are both in
        # the tensordict, so the partial-reset path of _reset is exactly what is needed.
        return self._reset(tensordict, tensordict_reset)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        history = tensordict.get(self.history_key, None)
        if history is None:
            raise KeyError(
                f"HistoryStack: {self.history_key!r} missing from the step input; "
                "call env.reset() first and pass its output (or step_mdp of the last step)."
            )
        if self._feature_dim is None:
            self._ensure_sizes()
        mask = tensordict.get(self.mask_key)
        obs = tensordict.get(self.observation_key)
        next_obs = next_tensordict.get(self.observation_key)
        action = tensordict.get(self.action_key)
        if self._obs_event_ndim != 1:
            obs = flatten_event(obs, self._obs_event_ndim)
            next_obs = flatten_event(next_obs, self._obs_event_ndim)
        if self._act_event_ndim != 1:
            action = flatten_event(action, self._act_event_ndim)
        if history.device.type == "cpu" and not history.requires_grad:
            new_history, new_mask = append_transition_numpy(history, mask, obs, action, next_obs)
        else:
            new_history, new_mask = self._append_transition_torch(history, mask, obs, action, next_obs)
        next_tensordict.set(self.history_key, new_history)
        next_tensordict.set(self.mask_key, new_mask)
        return next_tensordict

    def _append_transition_torch(
        self, history: Tensor, mask: Tensor, obs: Tensor, action: Tensor, next_obs: Tensor
    ) -> tuple[Tensor, Tensor]:
        """The device-agnostic path: shift by one slot and append ``(s, a, s' − s)``.

        ``history`` ``[*b, H, D]``, ``mask`` ``[*b, H]``; ``obs``/``next_obs`` ``[*b, o]``,
        ``action`` ``[*b, a]``.
        """
        if action.dtype != obs.dtype:
            action = self._cast(action)  # cheaper than the .to(dtype) transition_parts would do
        # Each torch op costs a few µs on CPU, as much as the arithmetic here, so the shift and the
        # append are one cat on the flattened history: [*b, H*D] minus the oldest D, plus the new.
        # (Basic slicing and view_as are measurably cheaper here than narrow and view(shape).)
        kept = history.flatten(-2)[..., self._feature_dim :]
        new_history = torch.cat([kept, *transition_parts(obs, action, next_obs)], dim=-1).view_as(history)
        new_mask = torch.cat([mask[..., 1:], self._true(mask)], dim=-1)
        return new_history, new_mask

    def _true(self, mask: Tensor) -> Tensor:
        """A cached ``[*batch, 1]`` True column (only ever read by cat, never handed out)."""
        key = (mask.shape[:-1], mask.device)
        true = self._true_cache.get(key)
        if true is None:
            true = torch.ones((*mask.shape[:-1], 1), dtype=torch.bool, device=mask.device)
            self._true_cache[key] = true
        return true

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError(
            "HistoryStack only acts inside an env (reset/step). For stored trajectories, use "
            "torchrl_domino.transforms.rebuild_history."
        )

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(history_len={self.history_len}, "
            f"observation_key={self.observation_key!r}, action_key={self.action_key!r}, "
            f"history_key={self.history_key!r}, mask_key={self.mask_key!r})"
        )
