"""Fitting a context model's input statistics on stored steps, before each training phase."""

from __future__ import annotations

from tensordict import TensorDictBase

from torchrl_domino import keys
from torchrl_domino.modules import fit_encoder_normalizer
from torchrl_domino.objectives import ContextModel
from torchrl_domino.transforms import rebuild_history


def fit_normalizers(model: ContextModel, data: TensorDictBase, history_len: int) -> None:
    """Fits every normaliser of ``model`` on the flat stored steps ``data`` ``[N]``: the dynamics'
    input and target statistics, and the encoders' history statistics (an encoder without a
    ``fit_normalizer`` is skipped)."""
    obs, action, next_obs = data[keys.OBSERVATION], data[keys.ACTION], data["next", keys.OBSERVATION]
    model.dynamics.fit_normalizers(obs, action, next_obs)
    history, mask = rebuild_history(data, history_len)
    for encoder in (model.context_encoder, model.trajectory_encoder):
        fit_encoder_normalizer(encoder, history, mask)
