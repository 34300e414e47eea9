"""DOMINO's overall objective: ``L = L_pre + L_NCE`` (paper Eq. 10)."""

from __future__ import annotations

from dataclasses import dataclass, fields

from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from torchrl_domino.objectives.infonce import DecomposedInfoNCELoss
from torchrl_domino.objectives.prediction import PredictionLoss
from torchrl_domino.objectives.relational import RelationalInterventionLoss


class DominoLoss(LossModule):
    """The weighted sum of a :class:`PredictionLoss` and an optional :class:`DecomposedInfoNCELoss`.

    The two terms stay separate entries, ``loss_prediction`` and ``loss_infonce`` (each already
    multiplied by its weight): a TorchRL trainer sums every ``loss_*`` entry, and a loop that follows
    Algorithm 1's update order (an encoder step on ``L_NCE``, then a step on ``L_pre``) can backprop
    them one at a time. All diagnostics of both terms are passed through.

    ``set_keys`` accepts the keys of both terms and forwards each to the terms that read it.

    An optional third term, RIA's :class:`RelationalInterventionLoss` (``relation_loss``, weighted by
    ``relation_weight``), is the ``loss_relation`` entry; :meth:`relation_terms` gives it alone.
    """

    @dataclass
    class _AcceptedKeys(
        PredictionLoss._AcceptedKeys,
        DecomposedInfoNCELoss._AcceptedKeys,
        RelationalInterventionLoss._AcceptedKeys,
    ):
        """Maintains default values for all configurable tensordict keys: those of every term.

        Attributes:
            observation, action, next_observation (NestedKey): the window's entries, as in
                :class:`PredictionLoss`. Default to ``("window", "observation")``, ...
            positive, negatives, same_episode, other_episodes (NestedKey): the contrastive
                sub-batches, as in :class:`DecomposedInfoNCELoss` (``same_episode`` and
                ``other_episodes`` also for :class:`RelationalInterventionLoss`). Default to
                ``"positive"``, ...
            setting_id, traj_ids (NestedKey): the ids that mask in-batch negatives, as in
                :class:`DecomposedInfoNCELoss`. Default to ``"setting_id"``, ``("collector", "traj_ids")``.
        """

    default_keys = _AcceptedKeys

    def __init__(
        self,
        prediction_loss: PredictionLoss,
        infonce_loss: DecomposedInfoNCELoss | None = None,
        prediction_weight: float = 1.0,
        infonce_weight: float = 1.0,
        relation_loss: RelationalInterventionLoss | None = None,
        relation_weight: float = 1.0,
    ) -> None:
        super().__init__()
        self.prediction_loss = prediction_loss
        self.infonce_loss = infonce_loss
        self.prediction_weight = prediction_weight
        self.infonce_weight = infonce_weight
        self.relation_loss = relation_loss
        self.relation_weight = relation_weight

    @property
    def terms(self) -> list[LossModule]:
        return [t for t in (self.prediction_loss, self.infonce_loss, self.relation_loss) if t is not None]

    @property
    def reads_episode_pairs(self) -> bool:
        """Whether a term reads the sampler's contrastive draws (``ContextBatchSampler(contrastive=)``)."""
        return self.infonce_loss is not None or self.relation_loss is not None

    @property
    def reads_sampled_negatives(self) -> bool:
        """Whether a term reads the sampler's ``negatives``/``other_episodes``
        (``ContextBatchSampler(draw_negatives=)``): sampled InfoNCE, and RIA's relation loss."""
        sampled = self.infonce_loss is not None and self.infonce_loss.reads_sampled_negatives
        return sampled or self.relation_loss is not None

    @property
    def sampler_options(self) -> dict[str, object]:
        """The :class:`~torchrl_domino.data.ContextBatchSampler` arguments these terms need drawn:
        ``contrastive`` (:attr:`reads_episode_pairs`), ``draw_negatives`` (:attr:`reads_sampled_negatives`)
        and InfoNCE's ``positives``; every sampler of a context model takes them from here."""
        positives = self.infonce_loss.positives if self.infonce_loss is not None else "setting"
        return {
            "contrastive": self.reads_episode_pairs,
            "draw_negatives": self.reads_sampled_negatives,
            "positives": positives,
        }

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self) -> list[NestedKey]:
        """The batch entries either term reads (each once, in the terms' order)."""
        return list(dict.fromkeys(key for term in self.terms for key in term.in_keys))

    def set_keys(self, **kwargs) -> None:
        super().set_keys(**kwargs)
        for term in self.terms:
            accepted = {f.name for f in fields(term.default_keys)}
            term.set_keys(**{k: v for k, v in kwargs.items() if k in accepted})

    def prediction_terms(self, tensordict: TensorDictBase) -> TensorDict:
        """:class:`PredictionLoss`'s outputs, with ``loss_prediction`` multiplied by its weight."""
        out = self.prediction_loss(tensordict)
        out["loss_prediction"] = self.prediction_weight * out["loss_prediction"]
        return out

    def infonce_terms(self, tensordict: TensorDictBase) -> TensorDict | None:
        """:class:`DecomposedInfoNCELoss`'s outputs, with ``loss_infonce`` multiplied by its weight;
        ``None`` for a preset without InfoNCE. Algorithm 1's update steps on each term alone."""
        if self.infonce_loss is None:
            return None
        out = self.infonce_loss(tensordict)
        out["loss_infonce"] = self.infonce_weight * out["loss_infonce"]
        return out

    def relation_terms(self, tensordict: TensorDictBase) -> TensorDict | None:
        """:class:`RelationalInterventionLoss`'s outputs, with ``loss_relation`` multiplied by its
        weight; ``None`` for a preset without it (every preset but ``ria``)."""
        if self.relation_loss is None:
            return None
        out = self.relation_loss(tensordict)
        out["loss_relation"] = self.relation_weight * out["loss_relation"]
        return out

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        out = self.prediction_terms(tensordict)
        for extra in (self.infonce_terms(tensordict), self.relation_terms(tensordict)):
            if extra is not None:
                out.update(extra)
        return out
