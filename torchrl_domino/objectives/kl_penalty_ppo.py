"""PPO with an adaptive KL penalty whose coefficient changes once per iteration (Algorithm 2).

The paper's Algorithm 2 (Appendix D.2) maximises ``E[r_t(θ) Â_t] − λ·KL[π_old | π_θ]`` for M updates,
then, once per iteration, multiplies λ by α when the KL exceeds β_high·KL_target and divides it by α
when the KL is under β_low·KL_target (the rule of Schulman et al. 2017, Sec. 4).

Why not TorchRL's :class:`~torchrl.objectives.KLPENPPOLoss` as it is: it adapts its ``beta`` (our λ)
inside every ``forward``, on one minibatch's KL. With 8 epochs × 4 minibatches that is 32 adaptations
per iteration, and a run of small KLs halves ``beta`` until float32 underflows to exactly ``0.0``, from
which doubling never recovers; the penalty is then gone and the unclipped ratio objective diverges
(docs/results.md, "What went wrong first", has the measured runs). This subclass keeps TorchRL's
surrogate, KL estimate, entropy and critic terms and only moves the adaptation to where Algorithm 2
puts it.

Its ``forward`` also has a faster path, with TorchRL's values (within float rounding) and its interface (a
tensordict in, the same ``TensorDict`` of losses out): see :class:`IterationKLPENPPOLoss`.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import Tensor
from torchrl.modules import TanhNormal
from torchrl.modules.distributions.utils import sample_and_log_prob
from torchrl.objectives import KLPENPPOLoss
from torchrl.objectives.common import AUTO_LOSS_MASK_KEYS
from torchrl.objectives.utils import distance_loss

from torchrl_domino.modules.tanh_normal import (
    TanhBounds,
    tanh_normal_log_prob_bounded,
    tanh_normal_log_prob_pre_tanh,
)

FORWARD_PATHS = ("torchrl", "modules", "written")


def normal_kl(loc_p: Tensor, scale_p: Tensor, loc_q: Tensor, scale_q: Tensor) -> Tensor:
    """KL[N(loc_p, scale_p) ‖ N(loc_q, scale_q)] summed over the last dim, as torch's registered
    ``kl_divergence`` of two ``Independent(Normal)`` computes it (and so of two equal-bound TanhNormals)."""
    var_ratio = (scale_p / scale_q).pow(2)
    t1 = ((loc_p - loc_q) / scale_q).pow(2)
    return (0.5 * (var_ratio + t1 - 1 - var_ratio.log())).sum(-1)


class IterationKLPENPPOLoss(KLPENPPOLoss):
    """:class:`~torchrl.objectives.KLPENPPOLoss` with λ (``beta``) adapted by :meth:`adapt_beta` only.

    ``forward`` is TorchRL's, with ``beta`` left as it was: call :meth:`adapt_beta` with the iteration's
    KL[π_old | π_θ] after the iteration's updates.

    **The faster forward** (``forward_path``). TorchRL's ``forward`` costs ~5× the arithmetic of the
    loss for a 64 × 64 MLP on CPU (``benchmarks/ppo_throughput.py``, ``update_ratio_vs_plain``): per call
    it copies the tensordict, swaps the parameters into the actor twice and the critic once
    (``to_module``), runs the actor twice (one for the ratio and the entropy, one for the KL), builds
    three ``TanhNormal`` objects (old, current ×2, each a chain of torch ``Transform`` objects) and
    scores the action through their inverse transforms. Where the actor is a ``TanhNormal`` actor whose
    first module writes ``loc`` and ``scale`` (:func:`~torchrl_domino.modules.make_actor`'s), the
    functional parameters are the modules' own tensors, and no option this path leaves out is set, the
    modules are called directly on the tensordict's tensors, once each:

    * ``"modules"``: the actor and the critic called once, one ``TanhNormal`` for the log-probability
      and the entropy draw, the KL in closed form (the one TorchRL finds registered for the pair);
    * ``"written"`` (the default): the same, the TanhNormal's log-probability and its one-draw entropy
      written out (:mod:`~torchrl_domino.modules.tanh_normal`): no distribution object at all;
    * ``"torchrl"``: TorchRL's own ``forward``, also the fallback elsewhere.

    Each term is TorchRL's (``tests/test_kl_penalty_ppo.py`` checks the three paths agree, losses and
    gradients, to float rounding): the same entropy draw from the global RNG, the same output keys.

    Args:
        *args, **kwargs: those of :class:`~torchrl.objectives.KLPENPPOLoss` (``dtarg`` is KL_target, 0.01;
            ``increment`` and ``decrement`` are α and 1/α, 2 and 0.5; ``beta`` is the first λ, 1).
        beta_min, beta_max: λ stays in this range, so a long run of small (or large) KLs can always be
            undone; the paper gives no bounds, and inside them the rule is unchanged.
        forward_path: ``"written"``, ``"modules"`` or ``"torchrl"`` (above).
    """

    def __init__(
        self,
        *args: Any,
        beta_min: float = 1e-4,
        beta_max: float = 1e4,
        forward_path: str = "written",
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        if not 0.0 < beta_min <= beta_max:
            raise ValueError(f"need 0 < beta_min <= beta_max; got beta_min={beta_min}, beta_max={beta_max}")
        self.beta_min, self.beta_max = beta_min, beta_max
        self.forward_path = forward_path

    @property
    def forward_path(self) -> str:
        return self._forward_path

    @forward_path.setter
    def forward_path(self, value: str) -> None:
        if value not in FORWARD_PATHS:
            raise ValueError(f"forward_path={value!r}; choose one of {', '.join(FORWARD_PATHS)}")
        self._forward_path = value
        self._fast = self._fast_parts() if value != "torchrl" else None

    def _fast_parts(self) -> dict[str, Any] | None:
        """What the faster forward calls, or ``None`` where it would not compute TorchRL's loss."""
        actor, critic = self.actor_network, self.critic_network
        if (
            self.delay_actor or self.clip_value is not None or self.max_importance_ratio is not None
            or self.normalize_advantage or self.advantage_norm is not None or self.separate_losses
            or not self.entropy_bonus or self.samples_mc_entropy != 1 or self._entropy_coeff_map is not None
            or self.reduction != "mean" or not self._has_critic or critic is None
        ):  # fmt: skip
            return None
        modules = list(getattr(actor, "module", []))
        if len(modules) != 2 or not isinstance(modules[0], TensorDictModule):
            return None
        params_module, dist_module = modules
        kwargs = dict(getattr(dist_module, "distribution_kwargs", None) or {})
        if (
            getattr(dist_module, "distribution_class", None) is not TanhNormal
            or set(kwargs) - {"low", "high"}
            or list(modules[0].out_keys) != ["loc", "scale"]
            or list(dist_module.in_keys) != ["loc", "scale"]
            or not isinstance(critic, TensorDictModule)
            or len(critic.out_keys) != 1
            or critic.out_keys[0] != self.tensor_keys.value
        ):
            return None
        if self.functional:  # the functional parameters must be the modules' own tensors
            for params, module in ((self.actor_network_params, actor), (self.critic_network_params, critic)):
                own = dict(module.named_parameters()) | dict(module.named_buffers())
                for name, tensor in params.flatten_keys(".").items():
                    if name not in own or own[name].data_ptr() != tensor.data_ptr():
                        return None
        low = torch.as_tensor(kwargs.get("low", -1.0))
        high = torch.as_tensor(kwargs.get("high", 1.0))
        return {
            "actor": params_module,
            "critic": critic,
            "low": low,
            "high": high,
            "bounds": TanhBounds(low, high),
        }

    # the faster path's check of the tensors shared with the modules is redone wherever they may change
    def _apply(self, *args: Any, **kwargs: Any) -> IterationKLPENPPOLoss:
        out = super()._apply(*args, **kwargs)
        self.forward_path = self._forward_path
        return out

    def load_state_dict(self, *args: Any, **kwargs: Any) -> Any:
        out = super().load_state_dict(*args, **kwargs)
        self.forward_path = self._forward_path
        return out

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        fast = self._fast
        if (
            fast is not None
            and tensordict.get(self.tensor_keys.advantage, None) is not None
            and not any(tensordict.get(key, None) is not None for key in AUTO_LOSS_MASK_KEYS)
        ):
            return self.fast_forward(tensordict, fast)
        beta = self.beta.detach().clone()
        out = super().forward(tensordict)
        self.beta.data.copy_(beta)  # undo the per-minibatch adaptation of the parent
        return out

    def fast_forward(self, tensordict: TensorDictBase, fast: dict[str, Any]) -> TensorDict:
        """The loss through ``forward_path`` ``"modules"`` or ``"written"``, on the networks ``fast`` holds
        (what ``forward`` resolved); public so a benchmark can time or compile it on its own."""
        keys = self.tensor_keys
        actor, critic = fast["actor"], fast["critic"]
        loc, scale = actor.module(*(tensordict.get(key) for key in actor.in_keys))
        action = tensordict.get(keys.action)
        if action.requires_grad:
            raise RuntimeError(f"tensordict stored {keys.action} requires grad.")
        prev_log_prob = tensordict.get(keys.sample_log_prob)
        if self._forward_path == "modules":
            dist = TanhNormal(loc, scale, low=fast["low"].to(loc), high=fast["high"].to(loc))
            log_prob = dist.log_prob(action)
        else:
            bounds = fast["bounds"].to(loc)
            log_prob = tanh_normal_log_prob_bounded(action, loc, scale, bounds)
        log_weight = (log_prob - prev_log_prob).unsqueeze(-1)
        kl_approx = (prev_log_prob - log_prob).unsqueeze(-1)
        advantage = tensordict.get(keys.advantage)
        kl = normal_kl(tensordict.get("loc"), tensordict.get("scale"), loc, scale).unsqueeze(-1)
        neg_loss = log_weight.exp() * advantage - self.beta * kl
        # TorchRL's Monte-Carlo entropy of a TanhNormal: one reparameterised draw, scored before the tanh
        if self._forward_path == "modules":
            _, draw_log_prob = sample_and_log_prob(dist, (1,), reparameterize=True)
            entropy = -draw_log_prob.mean(0).unsqueeze(-1)
        else:
            pre_tanh = loc + torch.empty_like(loc).normal_() * scale
            entropy = -tanh_normal_log_prob_pre_tanh(pre_tanh, loc, scale, bounds.log_half_range).unsqueeze(
                -1
            )
        state_value = critic.module(*(tensordict.get(key) for key in critic.in_keys))
        target_return = tensordict.get(keys.value_target)
        loss_critic = self.critic_coeff * distance_loss(
            target_return, state_value, loss_function=self.loss_critic_type
        )
        out = {
            "loss_objective": (-neg_loss).mean(),
            "kl": kl.detach(),
            "kl_approx": kl_approx.detach().mean(),
            "entropy": entropy.detach().mean(),
            "loss_entropy": self._weighted_loss_entropy(entropy).mean(),
            "loss_critic": loss_critic.mean(),
        }
        if self.log_explained_variance:
            with torch.no_grad():
                target, prediction = target_return.detach(), state_value.detach()
                residual = torch.var(target - prediction, correction=0, dim=0)
                total = torch.var(target, correction=0, dim=0)
                out["explained_variance"] = 1.0 - residual / (total + torch.finfo(target.dtype).eps)
        return TensorDict(out)

    @torch.no_grad()
    def adapt_beta(self, kl: float) -> float:
        """λ ← α·λ if ``kl`` > 1.5·KL_target, λ/α if ``kl`` < KL_target/1.5; returns the new λ."""
        if kl > self.dtarg * 1.5:
            self.beta.mul_(self.increment)
        elif kl < self.dtarg / 1.5:
            self.beta.mul_(self.decrement)
        self.beta.clamp_(self.beta_min, self.beta_max)
        return float(self.beta)
