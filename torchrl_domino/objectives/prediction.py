"""The transition-prediction objective of DOMINO and T-MCL (paper Eq. 9; Algorithm 1)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.objectives import LossModule

from torchrl_domino import keys
from torchrl_domino.modules import ContextEncoder, ContextualDynamics
from torchrl_domino.objectives.functional import gaussian_nll
from torchrl_domino.objectives.sub_batches import encode_sub_batches, nested_in_keys


class PredictionLoss(LossModule):
    """``L_pre = E[ −(1/H_f) Σ_{λ=t}^{t+H_f−1} log f_ϕ(s_{λ+1} | s_λ, a_λ, c_t) ]`` (Eq. 9).

    The context ``c_t = g_φ(τ*)`` is encoded once from the history before the window and conditions
    every one of the window's ``future_len`` one-step predictions (paper: H_future = 5). The Gaussian
    NLL is taken in normalised state-change units, averaged over state dims and window steps and summed
    over ensemble members (as PETS and T-MCL sum their networks' losses; so with E members the encoder
    gets E members' prediction gradient, and each member the bound penalty at a single model's weight).

    * ``multiple_choice=True`` (T-MCL): each window trains only its lowest-loss head (per ensemble
      member), so the heads specialise; ``False`` trains every head on every window (T-MCL's warm-up).
    * ``log_var_penalty`` weighs ``Σ max_log_var − Σ min_log_var`` (0.01 in PETS/T-MCL).

    The context encoder runs on the batch's root through its own ``in_keys`` (the anchor's
    ``history``/``history_mask`` by default, or the oracle's ``confounders``); the window's entries are
    ``tensor_keys``. ``in_keys`` lists every entry read.

    Returns ``loss_prediction`` and, as diagnostics, ``prediction_nll`` (without the penalty),
    ``prediction_mse_per_head`` ``[K]`` (normalised units) and ``chosen_head_histogram`` ``[K]`` (the
    fraction of windows each head won).
    """

    @dataclass
    class _AcceptedKeys:
        """Maintains default values for all configurable tensordict keys.

        This class defines which tensordict keys can be set using '.set_keys(key_name=key_value)' and
        their default values. The history the context is encoded from is read by the context encoder
        through its own ``in_keys``.

        Attributes:
            observation (NestedKey): The input tensordict key of the window's states
                ``s_t..s_{t+F−1}``, ``[B, F, o]``. Defaults to ``("window", "observation")``.
            action (NestedKey): The input tensordict key of the window's actions ``a_t..a_{t+F−1}``,
                ``[B, F, a]``. Defaults to ``("window", "action")``.
            next_observation (NestedKey): The input tensordict key of the window's next states
                ``s_{t+1}..s_{t+F}``, the targets, ``[B, F, o]``. Defaults to
                ``("window", "next_observation")``.
        """

        observation: NestedKey = (keys.WINDOW, keys.OBSERVATION)
        action: NestedKey = (keys.WINDOW, keys.ACTION)
        next_observation: NestedKey = (keys.WINDOW, keys.NEXT_OBSERVATION)

    default_keys = _AcceptedKeys
    out_keys = ("loss_prediction", "prediction_nll", "prediction_mse_per_head", "chosen_head_histogram")

    def __init__(
        self,
        dynamics: ContextualDynamics,
        context_encoder: ContextEncoder | None = None,
        multiple_choice: bool = True,
        log_var_penalty: float = 0.01,
        reduction: str = "mean",
    ) -> None:
        super().__init__()
        if dynamics.context_mode != "none" and context_encoder is None:
            raise ValueError(f"dynamics with context_mode={dynamics.context_mode!r} needs a context_encoder")
        self.dynamics = dynamics
        self.context_encoder = context_encoder if dynamics.context_mode != "none" else None
        self.multiple_choice = multiple_choice
        self.log_var_penalty = log_var_penalty
        self.reduction = reduction

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self) -> list[NestedKey]:
        """The batch entries read: the context encoder's ``in_keys`` at the root, and the window's."""
        read = [] if self.context_encoder is None else nested_in_keys(self.context_encoder, None)
        window = self.tensor_keys
        return [*read, window.observation, window.action, window.next_observation]

    def encode_context(self, tensordict: TensorDictBase) -> Tensor | None:
        """``c_t`` ``[B, N, m]`` from the history before the window (the root), or None without context."""
        if self.context_encoder is None:
            return None
        # no history_slots, as this loss has always run g_φ: sharing slots changes only float rounding
        (context,) = encode_sub_batches(self.context_encoder, {"anchor": tensordict}, share_slots=False)
        return context

    def window_nll(self, tensordict: TensorDictBase) -> tuple[Tensor, Tensor, Tensor]:
        """Per-window NLL ``[B, E, K]``, and the predicted means ``[B, F, E, K, o]`` and targets."""
        observation = tensordict.get(self.tensor_keys.observation)  # [B, F, o]
        action = tensordict.get(self.tensor_keys.action)
        next_observation = tensordict.get(self.tensor_keys.next_observation)
        context = self.encode_context(tensordict)
        if context is not None:
            context = context.unsqueeze(1)  # the same c_t for every step of the window
        mean, log_var = self.dynamics.module(observation, action, context)  # [B, F, E, K, o]
        target = self.dynamics.normalized_delta(observation, next_observation)[..., None, None, :]
        nll = gaussian_nll(mean, log_var, target).mean(-1)  # [B, F, E, K]
        return nll.mean(1), mean, target

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        per_window, mean, target = self.window_nll(tensordict)  # [B, E, K]
        num_heads = per_window.shape[-1]
        choice = per_window.detach().argmin(-1)  # [B, E]: the head with the lowest loss
        # Summed over the E members, as PETS and T-MCL sum their members' losses: each member's NLL
        # keeps a single model's weight against the bound penalty, which also sums over the members.
        # (A mean over members made the penalty E times stronger per member: under Adam the bounds
        # then crossed in ~20k steps, pinned the variance at e^10 and the members learned nothing.)
        if self.multiple_choice:
            per_sample = per_window.gather(-1, choice.unsqueeze(-1)).squeeze(-1).sum(-1)
        else:
            per_sample = per_window.mean(-1).sum(-1)
        nll = self._reduce_loss(per_sample)
        loss = nll + self.log_var_penalty * self.dynamics.log_var_bound_penalty()
        with torch.no_grad():
            mse = (mean - target).pow(2).mean(-1)  # [B, F, E, K]
            mse_per_head = mse.reshape(-1, num_heads).mean(0)
            histogram = torch.bincount(choice.reshape(-1), minlength=num_heads).to(mse.dtype)
            histogram = histogram / choice.numel()
        return TensorDict(
            {
                "loss_prediction": loss,
                "prediction_nll": nll.detach(),
                "prediction_mse_per_head": mse_per_head,
                "chosen_head_histogram": histogram,
            },
            batch_size=[],
        )
