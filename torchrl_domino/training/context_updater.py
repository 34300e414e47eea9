"""The gradient step of Algorithm 1 on a context model, shared by model-based training and by the
encoder pre-training of the model-free recipe."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torch import Tensor

from torchrl_domino.objectives import ContextModel


class NonFiniteLossError(RuntimeError):
    """A loss became NaN or inf; the run stops and keeps its last good checkpoint."""


class ContextModelUpdater:
    """Adam on a context model in Algorithm 1's order (App. B, Alg. 1):
    φ ← φ − α∇_φ L_NCE, then (φ, ϕ) ← (φ, ϕ) − α∇ L_pred (recomputed after the first step).

    Presets without InfoNCE skip the first step; ``none`` has no encoder and trains the dynamics only.

    Args:
        model: the preset's parts.
        lr: α, for the encoders and the dynamics.
    """

    def __init__(self, model: ContextModel, lr: float) -> None:
        self.model = model
        encoder_params = [
            p
            for module in (model.context_encoder, model.trajectory_encoder)
            if module is not None
            for p in module.parameters()
        ]
        self.encoder_optimizer = torch.optim.Adam(encoder_params, lr=lr) if encoder_params else None
        self.dynamics_optimizer = torch.optim.Adam(model.dynamics.parameters(), lr=lr)

    @property
    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        parts = {"encoder": self.encoder_optimizer, "dynamics": self.dynamics_optimizer}
        return {name: opt for name, opt in parts.items() if opt is not None}

    def step(self, batch: TensorDictBase, where: str = "") -> dict[str, float]:
        """One update on a :class:`~torchrl_domino.data.ContextBatchSampler` batch; returns the losses.

        Raises :class:`NonFiniteLossError` (naming ``where``) before stepping on a NaN or inf loss.
        """
        loss = self.model.loss
        out: dict[str, float] = {}
        if loss.infonce_loss is not None:
            infonce = loss.infonce_weight * loss.infonce_loss(batch)["loss_infonce"]
            _check_finite("loss_infonce", infonce, where)
            self.encoder_optimizer.zero_grad()
            infonce.backward()
            self.encoder_optimizer.step()
            out["loss_infonce"] = float(infonce.detach())
        prediction = loss.prediction_weight * loss.prediction_loss(batch)["loss_prediction"]
        _check_finite("loss_prediction", prediction, where)
        for optimizer in self.optimizers.values():
            optimizer.zero_grad()
        prediction.backward()
        for optimizer in self.optimizers.values():
            optimizer.step()
        out["loss_prediction"] = float(prediction.detach())
        return out

    def state_dict(self) -> dict[str, Any]:
        return {name: opt.state_dict() for name, opt in self.optimizers.items()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name, optimizer in self.optimizers.items():
            optimizer.load_state_dict(state[name])


def _check_finite(name: str, value: Tensor, where: str) -> None:
    if not bool(torch.isfinite(value)):
        raise NonFiniteLossError(f"{name} became {float(value)}{' in ' + where if where else ''}")
