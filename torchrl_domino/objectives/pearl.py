"""PEARL's loss (Rakelly et al., ICML 2019, Sec. 4.2 and Algorithm 1): SAC on π(a | s, z) and
Q(s, a, z), with z ~ q_φ(z | c), built on ``torchrl.objectives.SACLoss``.

For each of ``T`` settings (PEARL's tasks) in a meta-batch, a context set ``c_i`` of ``K`` transitions
gives q_φ(z | c_i) and one sample z_i (reparameterised); ``B`` RL transitions of the same setting are
scored with that z_i:

    L = L_critic(z) + L_actor(sg(z)) [+ L_α(sg(z))] + β · Σ_i KL(q_φ(z | c_i) ‖ N(0, I))

The inference network learns from the critic (Bellman) loss and the KL only: the actor (and α) read
a detached z, exactly as PEARL's ``agent.forward`` feeds ``task_z.detach()`` to the policy. The KL is
summed over the meta-batch's settings, as in PEARL's ``compute_kl_div``. Rewards are multiplied by
``reward_scale`` in the Bellman target (PEARL: 5, with a fixed α = 1, which sets the entropy weight).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.modules import ProbabilisticActor, ValueOperator
from torchrl.objectives import LossModule, SACLoss

from torchrl_domino import keys
from torchrl_domino.modules.pearl_context import (
    CONTEXT_SET,
    CONTEXT_SET_MASK,
    Z_LOC,
    Z_VAR,
    kl_to_standard_normal,
)


class PEARLLoss(LossModule):
    """SACLoss with z from PEARL's inference network, gradients routed as PEARL routes them.

    Args:
        inference: q_φ, a TensorDictModule ``context_set``, ``context_set_mask`` → ``z_loc``, ``z_var``
            (:func:`~torchrl_domino.modules.pearl_context.make_pearl_inference`).
        actor: π(a | s, z), reading ``observation`` and ``context`` (z as ``[*, 1, d]``).
        qvalue: Q(s, a, z), reading ``observation``, ``action``, ``context``; SACLoss makes two copies
            and their target copies.
        kl_weight: β (PEARL's ``kl_lambda``, 0.1).
        reward_scale: multiplies rewards in the Bellman target (PEARL: 5).
        gamma: the discount (0.99).
        alpha: SAC's entropy temperature, fixed unless ``fixed_alpha=False`` (PEARL: 1, fixed).
        fixed_alpha: keep α fixed (PEARL) or tune it to the ``"auto"`` target entropy.

    Input: a TensorDict of batch ``[T]`` holding ``context_set`` ``[T, K, D]``, ``context_set_mask``
    ``[T, K]`` and ``transitions``, a TensorDict ``[T, B]`` of stored steps (``observation``,
    ``action``, ``("next", ...)`` with ``reward``, ``done``, ``terminated``, ``observation``).
    Output: ``loss_qvalue``, ``loss_actor``, ``loss_alpha``, ``loss_kl`` (β·KL) and the diagnostics
    ``kl`` (mean per setting), ``alpha``, ``entropy``, ``z_var`` (mean posterior variance).
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of the input; rename them with :meth:`set_keys`.

        Attributes:
            context_set: the context transitions ``[T, K, D]``.
            context_set_mask: their validity ``[T, K]``.
            transitions: the RL batch ``[T, B]`` (a sub-TensorDict).
            latent: where z is written into the RL batch (and its ``"next"``), as ``[T, B, 1, d]``:
                the actor's and Q's context key.
            reward: the reward key of the RL batch, scaled by ``reward_scale``.
        """

        context_set: NestedKey = CONTEXT_SET
        context_set_mask: NestedKey = CONTEXT_SET_MASK
        transitions: NestedKey = "transitions"
        latent: NestedKey = keys.CONTEXT
        reward: NestedKey = ("next", "reward")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self,
        inference: TensorDictModule,
        actor: ProbabilisticActor,
        qvalue: ValueOperator,
        *,
        kl_weight: float = 0.1,
        reward_scale: float = 5.0,
        gamma: float = 0.99,
        alpha: float = 1.0,
        fixed_alpha: bool = True,
    ) -> None:
        super().__init__()
        self.inference = inference
        # SAC v2 (twin Q, target Q copies, no V-network): TorchRL's maintained form; PEARL's code
        # used SAC v1's V-network (docs/pearl.md). Squared error, as PEARL's MSE criterion.
        self.sac = SACLoss(
            actor,
            qvalue,
            num_qvalue_nets=2,
            loss_function="l2",
            alpha_init=alpha,
            fixed_alpha=fixed_alpha,
            action_spec=actor.spec,
        )
        self.sac.make_value_estimator(gamma=gamma)
        # SACLoss registers its target-entropy buffer on first use; made now, a fresh loss module has
        # the state_dict keys of a trained one (a checkpoint loads into it).
        _ = self.sac.target_entropy
        self.kl_weight = kl_weight
        self.reward_scale = reward_scale

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass  # the value estimator lives in self.sac

    def _with_latent(self, batch: TensorDictBase, z: torch.Tensor) -> TensorDictBase:
        """The flat RL batch ``[T·B]`` with z ``[T, d]`` as ``latent`` at t and t+1, rewards scaled."""
        latent = z[:, None, None, :].expand(*batch.shape, 1, z.shape[-1])
        out = batch.clone(False)
        out.set(self.tensor_keys.latent, latent)
        out.set(("next", *_as_tuple(self.tensor_keys.latent)), latent)
        out.set(self.tensor_keys.reward, batch.get(self.tensor_keys.reward) * self.reward_scale)
        return out.reshape(-1)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        posterior = self.inference(
            tensordict.select(self.tensor_keys.context_set, self.tensor_keys.context_set_mask)
        )
        loc, var = posterior.get(Z_LOC), posterior.get(Z_VAR)
        z = torch.distributions.Normal(loc, var.sqrt()).rsample()  # [T, d]
        kl = kl_to_standard_normal(loc, var)  # [T]
        batch = tensordict.get(self.tensor_keys.transitions)
        loss_qvalue, _ = self.sac.qvalue_v2_loss(self._with_latent(batch, z))
        # the actor (and α) see z without its gradient: q_φ learns from the critic and the KL only
        actor_batch = self._with_latent(batch, z.detach())
        loss_actor, actor_info = self.sac.actor_loss(actor_batch)
        log_prob = actor_info["log_prob"]
        return TensorDict(
            {
                "loss_qvalue": loss_qvalue,
                "loss_actor": loss_actor,
                "loss_alpha": self.sac.alpha_loss(log_prob).mean(),
                "loss_kl": self.kl_weight * kl.sum(),
                "kl": kl.detach().mean(),
                "alpha": self.sac.log_alpha.detach().exp(),
                "entropy": -log_prob.mean(),
                "z_var": var.detach().mean(),
            },
            batch_size=[],
        )


def _as_tuple(key: NestedKey) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)
