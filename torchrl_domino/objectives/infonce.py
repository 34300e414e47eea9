"""DOMINO's decomposed mutual-information objective (paper Sec. 4.2, Eq. 6–8; Appendix D.3)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor, nn
from torchrl.objectives import LossModule

from torchrl_domino import keys
from torchrl_domino.data.shared_factors import check_positives
from torchrl_domino.modules import ContextEncoder, TrajectoryEncoder
from torchrl_domino.objectives.cross_estimators import CrossEstimator, as_cross_estimator, check_cross_weight
from torchrl_domino.objectives.functional import in_batch_info_nce, info_nce
from torchrl_domino.objectives.sub_batches import encode_sub_batches, nested_in_keys

ANCHOR = "anchor"  # the name of the batch's root, the anchor's history, among the sub-batches
NEGATIVE_FORMS = ("sampled", "in_batch")


def check_negatives(name: str) -> str:
    if name not in NEGATIVE_FORMS:
        raise ValueError(f"negatives={name!r} is not allowed; choose one of {', '.join(NEGATIVE_FORMS)}")
    return name


class DecomposedInfoNCELoss(LossModule):
    """``L_NCE = Σ_i I_NCE(c_i; T) − Σ_{i≠j} I_NCE(c_i; c_j)`` (Eq. 6), returned as ``−L_NCE``.

    * ``I_NCE(c_i; T)`` (Eq. 7): the query is head i's context ``c_i = g_φ(τ*)_i`` of the anchor
      history; the positive is ``h_w(τ⁺)`` of a trajectory segment from the same confounder setting; the
      K−1 negatives are ``h_w(τ⁻_k)`` of segments from other settings. Temperature 0.004.
    * ``I_NCE(c_i; c_j)`` (Eq. 8): the query is ``c_i``; the positive is ``c_j⁺``, head j's context of
      another history from the same episode; the negatives are ``c_j⁻`` from other episodes.
      Temperature 0.1. Minimising it pushes the heads apart (disentanglement).

    ``cross_estimator``, a name or a
    :class:`~torchrl_domino.objectives.cross_estimators.CrossEstimator` (the interface the loss calls,
    so a user's own estimator can stand in), picks how ``Σ_{i≠j} I(c_i; c_j)`` is estimated (see
    :mod:`~torchrl_domino.objectives.cross_estimators`): ``"paper"`` is Eq. 8 unclamped, a lower bound
    that minimisation drives far below zero (down to about ``−2/τ``) by anti-aligning ``c_j⁺`` with
    ``c_i``; ``"floor"`` clamps each batch-mean estimate at 0; ``"club"`` is CLUB's upper bound with a
    learned Gaussian critic, minimal at independence; ``"hsic"``, ``"nhsic"``, ``"dcor"`` and ``"cca"``
    are kernel measures of dependence between the whitened heads over the batch's anchors (HSIC,
    normalised HSIC, distance correlation, Σ of squared canonical correlations), ≥ 0 and 0 only under
    independence (``cca``: linear independence), read from the anchors' contexts alone;
    ``"none"`` drops the cross terms. ``cross_weight`` multiplies the cross terms in ``L_NCE`` (the
    paper's 1): the kernel measures are not in nats, so their weight sets the balance with Eq. 7.
    A name is built by :func:`~torchrl_domino.objectives.cross_estimators.make_cross_estimator` for the
    encoder's ``num_contexts`` and ``context_dim`` (CLUB's critic ``critic_hidden_size`` wide); the
    object is the ``cross_estimator`` submodule, its trained part (CLUB's critic) :attr:`cross_critic`
    (a state dict from before, with CLUB's critic under ``cross_critic.``, still loads).

    ``negatives`` picks where the negatives come from:

    * ``"sampled"`` (the paper's form): the sampler's ``K − 1`` segments of other settings per anchor
      (``negatives``) and ``K − 1`` histories of other episodes (``other_episodes``), drawn for that
      anchor alone: ``h_w`` encodes ``B · K`` segments and ``g_φ`` ``B · (K + 1)`` histories a batch.
    * ``"in_batch"`` (the batch-contrastive form of SimCLR, CLIP and CURL): the other anchors' positives
      ``h_w(τ⁺_b')`` are anchor b's negatives in Eq. 7, except those of b's own setting; the other
      anchors' contexts ``c_j(τ*_b')`` are its negatives in Eq. 8, except those of b's own episode.
      ``h_w`` encodes ``B`` segments and ``g_φ`` ``2B`` histories, whatever ``K``; the number of
      negatives is ``B − 1`` minus the masked ones, so each estimate's ceiling (``log_k``) is about
      ``log B``, not ``log K``. It reads the ``setting_id`` and ``traj_ids`` of the root and
      ``positive`` (:class:`~torchrl_domino.data.ContextBatchSampler` writes them), and neither
      ``negatives`` nor ``other_episodes``.

    ``positives`` picks the τ⁺ of Eq. 7:

    * ``"setting"`` (the paper's): one segment of the anchor's setting, ``h_w(τ⁺)`` the key of every head;
    * ``"shared_factor"`` (``domino_factored``, :mod:`~torchrl_domino.data.shared_factors`): head ``i``
      has its own τ⁺_i, sharing only confounder ``i``'s value with the anchor, and its own τ⁻_i, whose
      ``u_i`` differs (sampled: ``positive`` ``[B, N]``, ``negatives`` ``[B, N, K−1]``; in-batch: the
      other anchors' τ⁺_i are head ``i``'s negatives unless their ``u_i`` equals the anchor's, read from
      ``confounders`` at the root and in ``positive``). It needs one head per confounder.

    With ``num_contexts = 1`` there are no cross terms: the loss is MINO's ``−I_NCE(c; T)``, and the
    ``same_episode``/``other_episodes`` sub-batches are not read.

    The batch is :class:`~torchrl_domino.data.ContextBatchSampler`'s: the anchor's history at the root,
    the others in the sub-tensordicts named by ``tensor_keys``. ``g_φ`` runs on the root, ``same_episode``
    and ``other_episodes``, ``h_w`` on ``positive`` and ``negatives``, each reading a sub-tensordict
    through its own ``in_keys`` (``history``/``history_mask`` by default): a batch with other history
    keys needs encoders built with those keys, and nothing here. ``in_keys`` lists every entry read.

    Beside its history key, an encoder with ``shares_slots`` (the set encoder) also reads
    ``<key>_slots`` with ``negatives="sampled"``, when every sub-batch has it (``history_slots``, as the
    sampler writes it), to run its per-transition network once per distinct transition; the estimates
    are the same without them.

    This is the paper's definition. The official release differs (batch-shuffled positives, other
    ensemble members' batches as negatives); see ``docs/components.md``.

    Returns a TensorDict with:
        * ``loss_infonce``: ``−L_NCE`` (batch-reduced with ``reduction``);
        * ``infonce_trajectory``: ``[N]``, each head's ``I_NCE(c_i; T)`` estimate in nats;
        * ``infonce_cross``: ``[N, N]``, the cross estimates (zero diagonal; InfoNCE, CLUB's with
          ``"club"``, the kernel statistic with ``"hsic"``, ``"nhsic"``, ``"dcor"``, ``"cca"``),
          unweighted;
          ``infonce_cross_sum``;
        * ``loss_cross_critic`` (``"club"`` only): the NLL of CLUB's critic, which trains the critic
          alone (sum it with ``loss_infonce``: each reaches only its own parameters); in general, every
          ``loss_*`` entry of the estimator's :class:`~torchrl_domino.objectives.cross_estimators.CrossTerms`;
        * ``log_k``: ``log K``, the ceiling of each ``I_NCE(c_i; T)`` estimate (``"in_batch"``: the
          batch mean of each row's ``log K_b``).
    """

    @dataclass
    class _AcceptedKeys:
        """Maintains default values for all configurable tensordict keys.

        This class defines which tensordict keys can be set using '.set_keys(key_name=key_value)' and
        their default values. Each is a sub-tensordict that an encoder reads through its own
        ``in_keys``; the anchor's history is at the batch's root.

        Attributes:
            positive (NestedKey): The input tensordict key of τ⁺, batch size ``[B]``: one segment from
                the anchor's confounder setting (Eq. 7), encoded by ``h_w``. Defaults to ``"positive"``.
            negatives (NestedKey): The input tensordict key of τ⁻_2..τ⁻_K, batch size ``[B, K−1]``:
                segments from other settings (Eq. 7), encoded by ``h_w``. Defaults to ``"negatives"``.
            same_episode (NestedKey): The input tensordict key of another history from the anchor's
                episode, batch size ``[B]``, encoded by ``g_φ`` into ``c_j⁺`` (Eq. 8). Defaults to
                ``"same_episode"``.
            other_episodes (NestedKey): The input tensordict key of histories from other episodes,
                batch size ``[B, K−1]``, encoded by ``g_φ`` into ``c_j⁻`` (Eq. 8). Defaults to
                ``"other_episodes"``.
            setting_id (NestedKey): The setting id ``[B]``, at the root (the anchor's) and in
                ``positive`` (its segment's); ``"in_batch"`` only, to mask same-setting negatives.
                Defaults to ``"setting_id"``.
            traj_ids (NestedKey): The trajectory id ``[B]`` of the anchor, at the root;
                ``"in_batch"`` only, to mask same-episode negatives of Eq. 8. Defaults to
                ``("collector", "traj_ids")``.
            confounders (NestedKey): The confounder values, at the root (the anchor's, ``[B, n]``) and
                in ``positive`` (each head's segment's, ``[B, n, n]``); ``"in_batch"`` with
                ``positives="shared_factor"`` only, to mask the negatives that share ``u_i``. Defaults
                to ``"confounders"``.
        """

        positive: NestedKey = keys.POSITIVE
        negatives: NestedKey = keys.NEGATIVES
        same_episode: NestedKey = keys.SAME_EPISODE
        other_episodes: NestedKey = keys.OTHER_EPISODES
        setting_id: NestedKey = keys.SETTING_ID
        traj_ids: NestedKey = keys.TRAJ_IDS
        confounders: NestedKey = keys.CONFOUNDERS

    default_keys = _AcceptedKeys
    out_keys = ("loss_infonce", "infonce_trajectory", "infonce_cross", "infonce_cross_sum", "log_k")

    def __init__(
        self,
        context_encoder: ContextEncoder,
        trajectory_encoder: TrajectoryEncoder,
        trajectory_temperature: float = 0.004,
        context_temperature: float = 0.1,
        cross_estimator: str | CrossEstimator = "floor",
        reduction: str = "mean",
        critic_hidden_size: int = 64,
        negatives: str = "sampled",
        cross_weight: float = 1.0,
        positives: str = "setting",
    ) -> None:
        super().__init__()
        self.negatives = check_negatives(negatives)
        self.positives = check_positives(positives)
        self.cross_weight = check_cross_weight(cross_weight)
        # An encoder that does not declare its context_dim is checked by its first batch instead.
        context_dim = getattr(context_encoder, "context_dim", trajectory_encoder.context_dim)
        if context_dim != trajectory_encoder.context_dim:
            raise ValueError(
                f"context_dim of the context encoder ({context_dim}) and of the "
                f"trajectory encoder ({trajectory_encoder.context_dim}) must match"
            )
        self.context_encoder = context_encoder
        self.trajectory_encoder = trajectory_encoder
        self.trajectory_temperature = trajectory_temperature
        self.context_temperature = context_temperature
        self.reduction = reduction
        num_contexts = getattr(context_encoder, "num_contexts", None)
        # registered after the encoders, so that the parameters' order (an optimiser's state) is theirs
        self.cross_estimator = as_cross_estimator(
            cross_estimator, num_contexts, trajectory_encoder.context_dim, critic_hidden_size
        )

    @property
    def cross_critic(self) -> nn.Module | None:
        """The cross estimator's trained part (CLUB's critic), ``None`` for the others: the trainers
        optimise it on its own ``loss_*`` entry and checkpoint it."""
        return self.cross_estimator.critic

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        # CLUB's critic was the loss's own ``cross_critic`` submodule before the estimators were objects
        legacy, current = prefix + "cross_critic.", prefix + "cross_estimator.critic."
        for key in [key for key in state_dict if key.startswith(legacy)]:
            state_dict[current + key[len(legacy) :]] = state_dict.pop(key)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def reads_sampled_negatives(self) -> bool:
        """Whether the batch must hold ``negatives`` and ``other_episodes`` (``negatives="sampled"``);
        a sampler need not draw them otherwise (``ContextBatchSampler(draw_negatives=)``)."""
        return self.negatives == "sampled"

    @property
    def in_keys(self) -> list[NestedKey]:
        """The batch entries read: ``g_φ``'s ``in_keys`` at the root (and in ``same_episode``, and
        ``other_episodes`` when sampled, when the cross terms need them), ``h_w``'s in ``positive``
        (and ``negatives`` when sampled); the ids that mask in-batch negatives."""
        sampled = self.reads_sampled_negatives
        read = nested_in_keys(self.context_encoder, None)
        for name in ("positive", "negatives") if sampled else ("positive",):
            read += nested_in_keys(self.trajectory_encoder, getattr(self.tensor_keys, name))
        num_contexts = getattr(self.context_encoder, "num_contexts", None)  # None: N > 1 may be read
        cross = self._needs_cross_histories(2 if num_contexts is None else num_contexts)
        if cross:
            for name in ("same_episode", "other_episodes") if sampled else ("same_episode",):
                read += nested_in_keys(self.context_encoder, getattr(self.tensor_keys, name))
        if not sampled:
            label = self.tensor_keys.confounders if self.factored else self.tensor_keys.setting_id
            read += [unravel_key(label), unravel_key((self.tensor_keys.positive, label))]
            if cross:
                read.append(unravel_key(self.tensor_keys.traj_ids))
        return read

    @property
    def factored(self) -> bool:
        return self.positives == "shared_factor"

    def _sub_batch(self, tensordict: TensorDictBase, name: str) -> TensorDictBase:
        if name == ANCHOR:
            return tensordict
        key = getattr(self.tensor_keys, name)
        sub = tensordict.get(key)
        if not isinstance(sub, TensorDictBase):
            raise KeyError(
                f"the batch has no sub-tensordict {key!r} (tensor_keys.{name}); its keys are "
                f"{sorted(map(str, tensordict.keys()))}"
            )
        return sub

    def _encode(
        self, encoder: TrajectoryEncoder | ContextEncoder, tensordict: TensorDictBase, names: Sequence[str]
    ) -> list[Tensor]:
        """``encoder`` on the sub-batches ``names`` (``"anchor"``: the root), in one call: each one's
        output ``[*S_k, *out]`` (``[B, N, m]`` for the anchor, ``[B, K-1, m]`` for ``negatives``, ...)."""
        sub_batches = {name: self._sub_batch(tensordict, name) for name in names}
        # Sharing pays for the sampled form's B·K segments, which repeat stored transitions about twice;
        # the in-batch form's B histories rarely do (1845 distinct slots of 2539 at a 4000-step buffer,
        # 2358 at 20 000), so deduplicating them would only make the step grow with the buffer.
        return encode_sub_batches(encoder, sub_batches, share_slots=self.reads_sampled_negatives)

    def trajectory_terms(self, context: Tensor, positive: Tensor, negatives: Tensor) -> Tensor:
        """``I_NCE(c_i; T)`` per sample and head, ``[B, N]`` (Eq. 7), from ``context`` ``[B, N, m]``
        and the embeddings ``h_w(τ⁺)`` ``[B, m]`` and ``h_w(τ⁻)`` ``[B, K-1, m]``, or per head
        (``positives="shared_factor"``) ``[B, N, m]`` and ``[B, N, K-1, m]``."""
        batch, num_contexts, dim = context.shape
        if self.factored and positive.dim() == 2:
            raise ValueError(_ONE_POSITIVE_PER_ANCHOR)
        if positive.dim() == 2:  # one key for every head
            positive = positive.unsqueeze(1).expand(batch, num_contexts, dim)
            negatives = negatives.unsqueeze(1).expand(batch, num_contexts, *negatives.shape[1:])
        elif positive.shape[1] != num_contexts:
            raise ValueError(
                f"positives='shared_factor' needs one head per confounder: the encoder writes "
                f"{num_contexts} context vectors, the batch has {positive.shape[1]} confounders' positives"
            )
        return info_nce(context, positive, negatives, self.trajectory_temperature)

    def cross_terms(self, context: Tensor, same: Tensor, others: Tensor) -> Tensor:
        """``I_NCE(c_i; c_j)`` per sample, ``[B, N(i), N(j)]`` with a zero diagonal (Eq. 8), from
        ``context`` and ``same`` ``[B, N, m]`` (c⁺, same episode) and ``others`` ``[B, K-1, N, m]``."""
        batch, num_contexts, dim = context.shape
        pairs = (batch, num_contexts, num_contexts)
        query = context.unsqueeze(2).expand(*pairs, dim)  # c_i
        positive = same.unsqueeze(1).expand(*pairs, dim)  # c_j⁺
        negatives = others.permute(0, 2, 1, 3).unsqueeze(1)  # [B, 1, N(j), K-1, m]
        negatives = negatives.expand(*pairs, *negatives.shape[-2:])
        cross = info_nce(query, positive, negatives, self.context_temperature)
        off_diagonal = ~torch.eye(num_contexts, dtype=torch.bool, device=cross.device)
        return cross * off_diagonal

    def in_batch_trajectory_terms(self, context: Tensor, positive: Tensor, is_negative: Tensor) -> Tensor:
        """``I_NCE(c_i; T)`` per sample and head, ``[B, N]``, with in-batch negatives: ``context``
        ``[B, N, m]``, the positives' embeddings ``h_w(τ⁺)`` ``[B, m]`` (each row's positive and the
        others' negatives), ``is_negative`` ``[B, B]`` (False where ``b'`` has ``b``'s setting); per
        head (``positives="shared_factor"``) ``[B, N, m]`` and ``[N, B, B]``."""
        query = context.transpose(0, 1)  # [N, B, m]
        keys_ = positive.transpose(0, 1) if positive.dim() == 3 else positive  # [N, B, m] or shared [B, m]
        terms = in_batch_info_nce(query, keys_, keys_, is_negative, self.trajectory_temperature)
        return terms.transpose(0, 1)

    def in_batch_negatives(self, tensordict: TensorDictBase) -> Tensor:
        """Which other anchors' positives are a row's negatives: ``[B, B]`` where their setting differs
        from the anchor's, or per head ``[N, B, B]`` (``shared_factor``) where their ``u_i`` does."""
        if not self.factored:
            setting = self.tensor_keys.setting_id
            positive_setting = tensordict.get(unravel_key((self.tensor_keys.positive, setting)))
            return _differs(tensordict.get(setting), positive_setting)
        label = self.tensor_keys.confounders
        anchor = tensordict.get(label)  # [B, n]
        segment = tensordict.get(unravel_key((self.tensor_keys.positive, label)))  # [B, n(head), n]
        own = segment.diagonal(dim1=-2, dim2=-1)  # [B, n]: head i's segment's u_i
        return torch.stack([_differs(anchor[:, i], own[:, i]) for i in range(anchor.shape[-1])])

    def in_batch_cross_terms(self, context: Tensor, same: Tensor, is_negative: Tensor) -> Tensor:
        """``I_NCE(c_i; c_j)`` per sample, ``[B, N(i), N(j)]`` with a zero diagonal, with in-batch
        negatives: the query ``c_i`` and the negatives ``c_j`` of the other anchors from ``context``
        ``[B, N, m]``, the positive ``c_j⁺`` from ``same`` ``[B, N, m]``, ``is_negative`` ``[B, B]``
        (False where ``b'`` is ``b``'s episode)."""
        heads = context.transpose(0, 1)  # [N, B, m]
        query, pool = heads.unsqueeze(1), heads.unsqueeze(0)  # [N(i), 1, B, m], [1, N(j), B, m]
        positive = same.transpose(0, 1).unsqueeze(0)
        cross = in_batch_info_nce(query, positive, pool, is_negative, self.context_temperature)
        off_diagonal = ~torch.eye(context.shape[1], dtype=torch.bool, device=cross.device)
        return cross.permute(2, 0, 1) * off_diagonal

    def context_trajectory_terms(self, context: Tensor, tensordict: TensorDictBase) -> Tensor:
        """:meth:`trajectory_terms` with the segments of ``tensordict`` encoded by h_w."""
        positive, negatives = self._encode(self.trajectory_encoder, tensordict, ("positive", "negatives"))
        return self.trajectory_terms(context, positive, negatives)

    def cross_context_terms(self, context: Tensor, tensordict: TensorDictBase) -> Tensor:
        """:meth:`cross_terms` with the histories of ``tensordict`` encoded by g_φ."""
        same, others = self._encode(self.context_encoder, tensordict, ("same_episode", "other_episodes"))
        return self.cross_terms(context, same, others)

    def _needs_cross_histories(self, num_contexts: int) -> bool:
        return num_contexts > 1 and self.cross_estimator.reads_cross_histories

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        num_contexts = getattr(self.context_encoder, "num_contexts", None)
        sampled = self.reads_sampled_negatives
        if num_contexts is not None and self._needs_cross_histories(num_contexts):
            names = (ANCHOR, "same_episode", "other_episodes") if sampled else (ANCHOR, "same_episode")
            context, same, *others = self._encode(self.context_encoder, tensordict, names)
        else:  # no cross histories to read (or an encoder that does not declare N: encode first)
            (context,) = self._encode(self.context_encoder, tensordict, (ANCHOR,))
            same, others = None, []
        if sampled:
            positive, negatives = self._encode(self.trajectory_encoder, tensordict, ("positive", "negatives"))
            trajectory = self.trajectory_terms(context, positive, negatives)  # [B, N]
            log_k = torch.tensor(math.log(negatives.shape[-2] + 1))  # [B, (N,) K-1, m]
        else:
            (positive,) = self._encode(self.trajectory_encoder, tensordict, ("positive",))
            if self.factored and positive.dim() == 2:
                raise ValueError(_ONE_POSITIVE_PER_ANCHOR)
            is_negative = self.in_batch_negatives(tensordict)
            if positive.dim() == 3 and positive.shape[1] != context.shape[1]:
                raise ValueError(
                    f"positives='shared_factor' needs one head per confounder: the encoder writes "
                    f"{context.shape[1]} context vectors, the batch has {positive.shape[1]} confounders"
                )
            trajectory = self.in_batch_trajectory_terms(context, positive, is_negative)
            log_k = (1 + is_negative.sum(-1)).float().log().mean()
        per_sample = -trajectory.sum(-1)  # [B]
        out = {}
        if context.shape[1] > 1:  # Eq. 6's cross terms, from the estimator
            reads = self.cross_estimator.reads_cross_histories
            infonce = self._cross(context, same, others, tensordict) if reads else None  # Eq. 8
            terms = self.cross_estimator(context, infonce)
            cross = terms.estimate
            per_sample = per_sample + self.cross_weight * terms.minimised.sum((-2, -1))
            out = {name: self._reduce_loss(loss) for name, loss in terms.losses.items()}
        else:
            cross = context.new_zeros(context.shape[0], context.shape[1], context.shape[1])
        return TensorDict(
            {
                **out,
                "loss_infonce": self._reduce_loss(per_sample),
                "infonce_trajectory": trajectory.detach().mean(0),
                "infonce_cross": cross.detach().mean(0),
                "infonce_cross_sum": cross.detach().sum((-2, -1)).mean(),
                "log_k": log_k,
            },
            batch_size=[],
        )

    def _cross(
        self, context: Tensor, same: Tensor | None, others: list[Tensor], tensordict: TensorDictBase
    ) -> Tensor:
        """Eq. 8's InfoNCE estimates ``[B, N, N]`` in the ``negatives`` form, encoding the cross histories
        here when ``forward`` could not (an encoder that does not declare ``num_contexts``)."""
        if not self.reads_sampled_negatives:
            if same is None:
                (same,) = self._encode(self.context_encoder, tensordict, ("same_episode",))
            trajectory = tensordict.get(self.tensor_keys.traj_ids)
            is_negative = _differs(trajectory, trajectory)
            return self.in_batch_cross_terms(context, same, is_negative)
        if same is None:
            return self.cross_context_terms(context, tensordict)
        return self.cross_terms(context, same, others[0])


_ONE_POSITIVE_PER_ANCHOR = (
    "positives='shared_factor' needs one positive per head ([B, N]); the batch has one per anchor: draw it "
    "with ContextBatchSampler(positives='shared_factor') (DominoLoss.sampler_options)"
)


def _differs(own: Tensor, other: Tensor) -> Tensor:
    """``[B, B]``: ``own[b] != other[b']`` off the diagonal (row b's own key is its positive, never a
    negative), the in-batch negatives' mask from per-row ids ``[B]``."""
    differs = own.reshape(-1, 1) != other.reshape(1, -1)
    return differs.fill_diagonal_(False)
