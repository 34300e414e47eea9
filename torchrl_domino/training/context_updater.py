"""The gradient step of Algorithm 1 on a context model, shared by model-based training and by the
encoder pre-training of the model-free recipe."""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import Tensor

from torchrl_domino.objectives import ContextModel
from torchrl_domino.training.weight_decay import check_weight_decays, layer_decay_groups
from torchrl_domino.utils.checks import check_non_negative
from torchrl_domino.utils.compute_dtype import ComputeDtype, module_device, resolve_compute_dtype


class NonFiniteLossError(RuntimeError):
    """A loss became NaN or inf; the run stops and keeps its last good checkpoint."""


def per_head_estimates(trajectory: Tensor, cross: Tensor) -> dict[str, float]:
    """Each head's ``I(c_i; T)`` (``infonce_trajectory_head<i>``, nats) from ``[N]``, and each ordered
    pair's cross estimate (``infonce_cross_head<i>_head<j>``) from ``[N, N]``: a head whose ``I(c_i; T)``
    falls to 0 has collapsed, the trivial way to independence."""
    out = {f"infonce_trajectory_head{i}": float(value) for i, value in enumerate(trajectory.tolist())}
    for i, row in enumerate(cross.tolist()):
        out.update({f"infonce_cross_head{i}_head{j}": float(v) for j, v in enumerate(row) if j != i})
    return out


class ContextModelUpdater:
    """Adam on a context model in Algorithm 1's order (App. B, Alg. 1):
    φ ← φ − α∇_φ L_NCE, then (φ, ϕ) ← (φ, ϕ) − α∇ L_pred (recomputed after the first step).

    Presets without InfoNCE skip the first step; ``none`` has no encoder and trains the dynamics only.
    ``ria`` replaces the first step by one on RIA's relation loss (g_φ and the relational head r). The
    official code runs its two train ops in one ``sess.run``, both from the same parameters; here the
    prediction step is recomputed after it, as after Algorithm 1's InfoNCE step.

    Args:
        model: the preset's parts.
        lr: α, for the encoders and the dynamics.
        compute_dtype: ``torch.bfloat16`` (or ``"bfloat16"``) to run the forward passes under
            autocast: about twice the speed on CPUs with bf16 matmuls for the flat encoder
            (docs/performance.md), emulated and many times slower on a CPU without them (one warning).
            ``"auto"``: bfloat16 only where the model's device runs it natively
            (:mod:`torchrl_domino.utils.compute_dtype`). The parameters, the optimizer state and the losses'
            math (the InfoNCE critics, the Gaussian NLL) stay in float32. ``None`` or ``"float32"``:
            the model's float32. The choice and its reason are :attr:`compute_choice`.
        dynamics_weight_decays, encoder_weight_decays: per-layer L2 coefficients on the weights of the
            dynamics' and the context encoder's linear layers, input layer first, the last one for the
            remaining layers (:mod:`~torchrl_domino.training.weight_decay`; the official code's
            ``weight_decays`` and ``context_weight_decays``). Empty: no decay (the appendix's text).
    """

    def __init__(
        self,
        model: ContextModel,
        lr: float,
        compute_dtype: ComputeDtype | torch.dtype | str | None = None,
        dynamics_weight_decays: Sequence[float] = (),
        encoder_weight_decays: Sequence[float] = (),
    ) -> None:
        check_non_negative(lr=lr)  # as Adam: 0 freezes the weights (a test holds them fixed)
        check_weight_decays("dynamics_weight_decays", dynamics_weight_decays)
        check_weight_decays("encoder_weight_decays", encoder_weight_decays)
        self.model = model
        self.compute_choice = resolve_compute_dtype(compute_dtype, module_device(model.dynamics))
        infonce = model.loss.infonce_loss
        relation = model.loss.relation_loss
        encoder_modules = (
            model.context_encoder,
            model.trajectory_encoder,
            None if infonce is None else infonce.cross_critic,  # CLUB's critic, on its own loss
            None if relation is None else relation.relational_head,  # RIA's r, on the relation loss
        )
        # the official code decays the context encoder's layers only, not the trajectory encoder's
        encoder_groups = layer_decay_groups(encoder_modules, model.context_encoder, encoder_weight_decays)
        self.encoder_optimizer = (
            torch.optim.Adam(encoder_groups, lr=lr, fused=True)
            if any(group["params"] for group in encoder_groups)
            else None
        )
        self.dynamics_optimizer = torch.optim.Adam(
            layer_decay_groups([model.dynamics], model.dynamics, dynamics_weight_decays), lr=lr, fused=True
        )
        self._context_params = (
            [] if model.context_encoder is None else list(model.context_encoder.parameters())
        )

    @property
    def compute_dtype(self) -> torch.dtype | None:
        """The forward passes' autocast dtype; ``None``: float32, no autocast."""
        return self.compute_choice.autocast_dtype

    @property
    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        parts = {"encoder": self.encoder_optimizer, "dynamics": self.dynamics_optimizer}
        return {name: opt for name, opt in parts.items() if opt is not None}

    def step(self, batch: TensorDictBase, where: str = "") -> dict[str, float]:
        """One update on a :class:`~torchrl_domino.data.ContextBatchSampler` batch; returns the losses,
        the cross and trajectory estimates with their ceiling ``infonce_log_k`` (nats; their sums and
        :func:`per_head_estimates`' per head and per pair), and the norms
        of the context encoder's gradients from each loss (``grad_norm_infonce``,
        ``grad_norm_prediction``: how the two pull on g_φ; for ``ria``, ``grad_norm_relation`` and the
        relation loss's diagnostics).

        Raises :class:`NonFiniteLossError` (naming ``where``) before stepping on a NaN or inf loss.
        """
        loss = self.model.loss
        out: dict[str, float] = {}
        if loss.infonce_loss is not None:
            with self._autocast(batch):
                terms = loss.infonce_terms(batch)  # weighted by DominoLoss, the weights' one home
            infonce = terms["loss_infonce"]
            _check_finite("loss_infonce", infonce, where)
            total = infonce
            if "loss_cross_critic" in terms:
                critic = terms["loss_cross_critic"]
                _check_finite("loss_cross_critic", critic, where)
                total = total + critic  # reaches the critic only (see DecomposedInfoNCELoss)
                out["loss_cross_critic"] = float(critic.detach())
            out["grad_norm_infonce"] = self._encoder_step(total)
            out["loss_infonce"] = float(infonce.detach())
            out["infonce_trajectory_sum"] = float(terms["infonce_trajectory"].sum())
            out["infonce_cross_sum"] = float(terms["infonce_cross_sum"])
            out.update(per_head_estimates(terms["infonce_trajectory"], terms["infonce_cross"]))
            out["infonce_log_k"] = float(terms["log_k"])  # the ceiling: log K sampled, about log B in-batch
        if loss.relation_loss is not None:
            out.update(self._relation_step(batch, where))
        with self._autocast(batch):
            prediction = loss.prediction_terms(batch)["loss_prediction"]
        _check_finite("loss_prediction", prediction, where)
        for optimizer in self.optimizers.values():
            optimizer.zero_grad()
        prediction.backward()
        if self._context_params:
            out["grad_norm_prediction"] = _grad_norm(self._context_params)
        for optimizer in self.optimizers.values():
            optimizer.step()
        out["loss_prediction"] = float(prediction.detach())
        return out

    def _encoder_step(self, total: Tensor) -> float:
        """One encoder-optimizer step on ``total``; returns the norm of g_φ's gradient from it."""
        self.encoder_optimizer.zero_grad()
        total.backward()
        grad_norm = _grad_norm(self._context_params)
        self.encoder_optimizer.step()
        return grad_norm

    def _relation_step(self, batch: TensorDictBase, where: str) -> dict[str, float]:
        """RIA's step on g_φ and r: the weighted relation loss, its gradient norm on g_φ and the
        relation diagnostics (σ(r) and intervention distances of the positive and other pairs)."""
        with self._autocast(batch):
            terms = self.model.loss.relation_terms(batch)  # weighted by DominoLoss
        relation = terms["loss_relation"]
        _check_finite("loss_relation", relation, where)
        out = {"grad_norm_relation": self._encoder_step(relation)}
        out.update({name: float(value.detach()) for name, value in terms.items()})
        return out

    def _autocast(self, batch: TensorDictBase) -> contextlib.AbstractContextManager:
        if self.compute_dtype is None:
            return contextlib.nullcontext()
        device = batch.device.type if batch.device is not None else "cpu"
        return torch.autocast(device, dtype=self.compute_dtype)

    def state_dict(self) -> dict[str, Any]:
        return {name: opt.state_dict() for name, opt in self.optimizers.items()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name, optimizer in self.optimizers.items():
            optimizer.load_state_dict(state[name])


def _check_finite(name: str, value: Tensor, where: str) -> None:
    if not bool(torch.isfinite(value)):
        raise NonFiniteLossError(f"{name} became {float(value)}{' in ' + where if where else ''}")


def _grad_norm(parameters: list[torch.nn.Parameter]) -> float:
    grads = [p.grad for p in parameters if p.grad is not None]
    return float(torch.nn.utils.get_total_norm(grads)) if grads else 0.0  # one foreach kernel
