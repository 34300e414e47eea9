"""One gradient step of Algorithm 1: our ``ContextModelUpdater`` against the same step in plain PyTorch.

Both contenders train the same DOMINO model (HalfCheetah-m-d sizes by default: o = 17, a = 6, N = 2
contexts of m = 10; g_φ and h_w of the chosen ``--encoders`` architecture; the 4 × 200 Swish dynamics
with 3 heads, context at the input) on the same paper-sized batch (App. D.1: 128 anchors, K − 1 = 15
negatives, H = 10, H_future = 5), in Algorithm 1's order: an Adam step of the encoders on L_NCE
(floored cross terms, the recipes' default), then an Adam step of encoder and dynamics on L_pred.

* **ours**: ``ContextModelUpdater.step(batch)`` on the ``ContextBatchSampler`` tensordict, with
  everything the recipes get from it (the loss modules' tensordict plumbing, the diagnostics, the
  per-loss gradient norms, the non-finite checks). ``ours bf16`` (only where the CPU runs bf16
  natively) is the same with ``compute_dtype="bfloat16"`` (``algo.compute_dtype``: autocast forward
  passes, float32 parameters and losses' math).
* **plain**: a hand-written function on raw tensors, ``F.linear`` on a copy of the same parameters,
  the same losses written out (no tensordict, no modules, no diagnostics), and two ``torch.optim.Adam``.

Before timing, the script checks that the two compute the same losses from the same weights. Each
round draws one batch (not timed) and times one step of every contender on it, interleaved; each
contender reports the median. The replay buffer holds 20 random trajectories of 200 steps (10
settings × 2 episodes, the size of the paper's second iteration): a step's cost does not depend on the
values (``--trajectories 100``: the size after the paper's last iteration, where fewer slots repeat).
The last line is ``ratio_vs_plain=<plain ms / ours ms>`` for the recipes' default encoder
(``set``), fp32 against fp32: 1.0 means our abstractions cost nothing; the bf16 ratio comes before it.

    python benchmarks/train_step.py            # ~2 min on the 2-core CPU
    python benchmarks/train_step.py --quick    # < 40 s
"""

from __future__ import annotations

import argparse
import copy
import math
import statistics
import time
from collections.abc import Callable
from functools import partial

import torch
import torch.nn.functional as F  # noqa: N812  (the conventional alias)
from tensordict import TensorDict, TensorDictBase
from torch import Tensor, nn
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino import keys
from torchrl_domino.compute_dtype import resolve_compute_dtype
from torchrl_domino.data import ContextBatchSampler
from torchrl_domino.machine import machine_header
from torchrl_domino.modules import ContextEncoder
from torchrl_domino.modules.history_bodies import FlatHistoryBody, SetHistoryBody
from torchrl_domino.objectives import ContextModel, build_context_model
from torchrl_domino.training import ContextModelUpdater, fit_normalizers
from torchrl_domino.training.envs import env_info

BATCH, NEGATIVES, HISTORY, FUTURE, LR = 128, 15, 10, 5, 1e-4
TRAJECTORIES, STEPS = 20, 200


# ---------------------------------------------------------------------------------------------- data
def replay_buffer(
    obs_dim: int, act_dim: int, num_confounders: int, seed: int, trajectories: int = TRAJECTORIES
) -> TensorDictReplayBuffer:
    """``trajectories`` random trajectories of 200 steps, two per setting, in the recipes' layout."""
    gen = torch.Generator().manual_seed(seed)
    n = trajectories * STEPS
    obs = torch.randn(n, obs_dim, generator=gen)
    data = TensorDict(
        {
            keys.OBSERVATION: obs,
            keys.ACTION: torch.rand(n, act_dim, generator=gen) * 2 - 1,
            ("next", keys.OBSERVATION): obs + 0.1 * torch.randn(n, obs_dim, generator=gen),
            keys.TRAJ_IDS: torch.arange(trajectories).repeat_interleave(STEPS),
            keys.SETTING_ID: (torch.arange(trajectories) // 2).repeat_interleave(STEPS),
            keys.CONFOUNDERS: torch.randn(n, num_confounders, generator=gen),
        },
        batch_size=[n],
    )
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(n))
    buffer.extend(data)
    return buffer


def raw_batch(batch: TensorDictBase) -> dict[str, Tensor]:
    """The tensors the plain step reads, pulled out of the sampler's tensordict (not timed)."""
    names = {
        "history": keys.HISTORY,
        "positive": keys.POSITIVE,
        "negatives": keys.NEGATIVES,
        "same": keys.SAME_EPISODE,
        "others": keys.OTHER_EPISODES,
    }
    out = {}
    for name, key in names.items():
        sub = batch if key == keys.HISTORY else batch.get(key)
        out[name] = sub.get(keys.HISTORY)
        out[f"{name}_mask"] = sub.get(keys.HISTORY_MASK)
    window = batch.get(keys.WINDOW)
    out["obs"] = window.get(keys.OBSERVATION)
    out["action"] = window.get(keys.ACTION)
    out["next_obs"] = window.get(keys.NEXT_OBSERVATION)
    return out


# ---------------------------------------------------------------------------------------------- plain
def _layers(module: nn.Module) -> list[tuple[Tensor, Tensor]]:
    return [(m.weight, m.bias) for m in module.modules() if isinstance(m, nn.Linear)]


def _mlp(x: Tensor, layers: list[tuple[Tensor, Tensor]], act: Callable, last: bool = False) -> Tensor:
    for i, (weight, bias) in enumerate(layers):
        x = F.linear(x, weight, bias)
        if last or i < len(layers) - 1:
            x = act(x)
    return x


def plain_body(body: nn.Module) -> Callable[[Tensor, Tensor], Tensor]:
    """The history body as a closure over its parameters: ``[*, H, D], [*, H] -> [*, out]``."""
    mean, std = body.normalizer.mean, body.normalizer.std
    if isinstance(body, FlatHistoryBody):
        layers = _layers(body.mlp)

        def flat(history: Tensor, mask: Tensor) -> Tensor:
            slots = (history - mean) / std * mask.unsqueeze(-1)
            x = torch.cat([slots.flatten(-2), mask.float()], dim=-1)
            return _mlp(x, layers, F.relu)

        return flat
    if not isinstance(body, SetHistoryBody) or body.pooling != "mean":
        raise ValueError(f"no plain version of {type(body).__name__}")
    phi, rho = _layers(body.phi), _layers(body.rho)

    def pooled(history: Tensor, mask: Tensor) -> Tensor:
        valid = mask.float()
        features = _mlp((history - mean) / std, phi, F.relu)
        weights = valid / valid.sum(-1, keepdim=True).clamp_min(1.0)
        pool = (weights.unsqueeze(-1) * features).sum(-2)
        x = F.relu(torch.cat([pool, valid.sum(-1, keepdim=True).log1p()], dim=-1))
        return _mlp(x, rho, F.relu)

    return pooled


def _info_nce(query: Tensor, positive: Tensor, negatives: Tensor, temperature: float) -> Tensor:
    candidates = F.normalize(torch.cat([positive.unsqueeze(-2), negatives], dim=-2), dim=-1)
    logits = (candidates @ F.normalize(query, dim=-1).unsqueeze(-1)).squeeze(-1) / temperature
    return logits[..., 0] - torch.logsumexp(logits, dim=-1) + math.log(candidates.shape[-2])


class PlainStep:
    """The same update, written out on raw tensors over a copy of ``model``'s parameters."""

    def __init__(self, model: ContextModel) -> None:
        model = copy.deepcopy(model)
        self.encoder = model.context_encoder.module
        self.num_contexts, self.context_dim = self.encoder.num_contexts, self.encoder.context_dim
        self.g = plain_body(self.encoder.body)
        self.h = plain_body(model.trajectory_encoder.module.body)
        net = model.dynamics.module
        self.net = net
        self.trunk, self.heads = _layers(net.core.trunk), net.core.heads
        infonce = model.loss.infonce_loss
        self.tau_t, self.tau_c = infonce.trajectory_temperature, infonce.context_temperature
        encoder_params = [*model.context_encoder.parameters(), *model.trajectory_encoder.parameters()]
        self.encoder_opt = torch.optim.Adam(encoder_params, lr=LR)
        self.dynamics_opt = torch.optim.Adam(net.parameters(), lr=LR)

    def context(self, history: Tensor, mask: Tensor) -> Tensor:
        return self.g(history, mask).unflatten(-1, (self.num_contexts, self.context_dim))

    def infonce(self, b: dict[str, Tensor]) -> Tensor:
        context = self.context(b["history"], b["history_mask"])  # [B, N, m]
        batch, n, m = context.shape
        positive = self.h(b["positive"], b["positive_mask"])  # [B, m]
        negatives = self.h(b["negatives"], b["negatives_mask"])  # [B, K-1, m]
        trajectory = _info_nce(
            context,
            positive.unsqueeze(1).expand(batch, n, m),
            negatives.unsqueeze(1).expand(batch, n, *negatives.shape[1:]),
            self.tau_t,
        )
        same = self.context(b["same"], b["same_mask"])  # [B, N, m]
        others = self.context(b["others"], b["others_mask"])  # [B, K-1, N, m]
        pairs = (batch, n, n, m)
        cross = _info_nce(
            context.unsqueeze(2).expand(pairs),
            same.unsqueeze(1).expand(pairs),
            others.permute(0, 2, 1, 3).unsqueeze(1).expand(batch, n, n, *others.shape[1:2], m),
            self.tau_c,
        ) * ~torch.eye(n, dtype=torch.bool)
        cross = cross * (cross.detach().mean(0) > 0)  # the floor
        return (-trajectory.sum(-1) + cross.sum((-2, -1))).mean()

    def prediction(self, b: dict[str, Tensor]) -> Tensor:
        net, obs = self.net, b["obs"]
        context = self.context(b["history"], b["history_mask"]).flatten(-2).unsqueeze(1)  # [B, 1, N·m]
        x = (torch.cat([obs, b["action"]], dim=-1) - net.input_normalizer.mean) / net.input_normalizer.std
        x = torch.cat([x, context.expand(*x.shape[:-1], -1)], dim=-1)
        out = self.heads(_mlp(x, self.trunk, F.silu, last=True)).unflatten(-1, (-1, 2, obs.shape[-1]))
        mean, raw = out.unbind(-2)  # [B, F, K, o]
        core = net.core
        log_var = core.max_log_var - F.softplus(core.max_log_var - raw)
        log_var = core.min_log_var + F.softplus(log_var - core.min_log_var)
        target = (b["next_obs"] - obs - net.delta_normalizer.mean) / net.delta_normalizer.std
        nll = (0.5 * ((mean - target.unsqueeze(-2)) ** 2 * torch.exp(-log_var) + log_var)).mean((-1, 1))
        best = nll.gather(-1, nll.detach().argmin(-1, keepdim=True)).mean()  # multiple choice
        return best + 0.01 * (core.max_log_var.sum() - core.min_log_var.sum())

    def step(self, b: dict[str, Tensor]) -> None:
        self.encoder_opt.zero_grad()
        self.infonce(b).backward()
        self.encoder_opt.step()
        self.encoder_opt.zero_grad()
        self.dynamics_opt.zero_grad()
        self.prediction(b).backward()
        self.encoder_opt.step()
        self.dynamics_opt.step()


# ---------------------------------------------------------------------------------------------- run
def build(
    env: str, encoder: str, seed: int, trajectories: int = TRAJECTORIES
) -> tuple[ContextModel, ContextBatchSampler]:
    info = env_info(f"domino_envs/{env}")
    torch.manual_seed(seed)
    factory = partial(ContextEncoder, history_len=HISTORY, context_dim=10, architecture=encoder)
    num_confounders = len(info.confounder_space.names)
    model = build_context_model(
        "domino", info.obs_dim, info.act_dim, num_confounders, encoder_factory=factory
    )
    buffer = replay_buffer(info.obs_dim, info.act_dim, num_confounders, seed, trajectories)
    fit_normalizers(model, buffer[: len(buffer)], HISTORY)
    return model, paper_sampler(buffer, seed)


def paper_sampler(buffer: TensorDictReplayBuffer, seed: int) -> ContextBatchSampler:
    """Paper-sized DOMINO batches from ``buffer``."""
    return ContextBatchSampler(
        buffer,
        history_len=HISTORY,
        future_len=FUTURE,
        num_negatives=NEGATIVES,
        batch_size=BATCH,
        generator=torch.Generator().manual_seed(seed),
    )


def check_agreement(model: ContextModel, plain: PlainStep, batch: TensorDictBase) -> float:
    """Largest |difference| between our and the plain losses from the same weights."""
    raw = raw_batch(batch)
    with torch.no_grad():
        ours = (
            model.loss.infonce_loss(batch)["loss_infonce"],
            model.loss.prediction_loss(batch)["loss_prediction"],
        )
        theirs = (plain.infonce(raw), plain.prediction(raw))
    return max(float((a - b).abs()) for a, b in zip(ours, theirs, strict=True))


def timed(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def measure(
    env: str, encoder: str, rounds: int, warmup: int, seed: int, trajectories: int, bf16: bool
) -> dict[str, float]:
    model, sampler = build(env, encoder, seed, trajectories)
    plain = PlainStep(model)
    gap = check_agreement(model, plain, sampler.sample())
    print(f"[{encoder}] ours and plain losses from the same weights differ by at most {gap:.2e}")
    if gap > 1e-3:
        raise SystemExit(f"the plain step does not compute our losses (gap {gap:.3g}): fix the benchmark")
    ours = ContextModelUpdater(model, LR)
    # each contender takes (tensordict batch, raw tensors) and uses the one it is written for
    contenders: dict[str, Callable[[TensorDictBase, dict[str, Tensor]], object]] = {
        "ours fp32": lambda batch, raw: ours.step(batch),
        "plain fp32": lambda batch, raw: plain.step(raw),
    }
    if bf16:  # only where bf16 is native: elsewhere it would time torch's emulation
        ours_bf16 = ContextModelUpdater(copy.deepcopy(model), LR, compute_dtype="bfloat16")
        contenders["ours bf16"] = lambda batch, raw: ours_bf16.step(batch)
    times: dict[str, list[float]] = {name: [] for name in contenders}
    for i in range(warmup + rounds):
        batch = sampler.sample()
        raw = raw_batch(batch)
        for name, step in contenders.items():
            elapsed = timed(partial(step, batch, raw))
            if i >= warmup:
                times[name].append(elapsed)
    return {name: statistics.median(values) * 1e3 for name, values in times.items()}


def slot_reuse(seed: int) -> None:
    """How many of a batch's history slots are distinct stored transitions, at each paper iteration's
    buffer size (10 · (k + 1) trajectories of 200 steps): what a set encoder that ran φ once per
    distinct transition would save. Weighted by each iteration's gradient steps (50 epochs)."""
    print("slot reuse (--slot-reuse): distinct stored transitions among a batch's valid history slots")
    totals = {"g_phi": [0, 0], "h_w": [0, 0]}
    parts = {
        "g_phi": (keys.HISTORY, keys.SAME_EPISODE, keys.OTHER_EPISODES),
        "h_w": (keys.POSITIVE, keys.NEGATIVES),
    }
    for k in range(10):
        trajectories = 10 * (k + 1)
        n = trajectories * STEPS
        sampler = paper_sampler(replay_buffer(1, 1, 1, seed, trajectories), seed)
        batch, steps = sampler.sample(), 50 * -(-n // BATCH)
        line = [f"buffer {n:6d}:"]
        for encoder, names in parts.items():
            subs = [batch if name == keys.HISTORY else batch.get(name) for name in names]
            ids = torch.cat([sub[keys.HISTORY_SLOTS][sub[keys.HISTORY_MASK]] for sub in subs])
            distinct = ids.unique().numel()
            totals[encoder][0] += steps * ids.numel()
            totals[encoder][1] += steps * distinct
            line.append(f"{encoder} {distinct}/{ids.numel()}")
        print("  " + "  ".join(line))
    for encoder, (slots, distinct) in totals.items():
        print(
            f"  over a paper-budget run, {encoder} evaluates each distinct slot {slots / distinct:.2f} times"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="HalfCheetah-m-d-v0", help="a domino_envs id without the prefix")
    parser.add_argument("--encoders", nargs="+", default=["mlp", "set"], choices=["mlp", "set"])
    parser.add_argument("--rounds", type=int, default=40, help="interleaved timed steps per contender")
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--trajectories",
        type=int,
        default=TRAJECTORIES,
        help="200-step trajectories in the buffer: 20 as after the paper's 2nd iteration, 100 after its last",
    )
    parser.add_argument("--quick", action="store_true", help="10 rounds, 2 warm-up steps")
    parser.add_argument("--slot-reuse", action="store_true", help="only count repeated history slots")
    args = parser.parse_args()
    if args.slot_reuse:
        slot_reuse(args.seed)
        return
    if args.quick:
        args.rounds, args.warmup = 10, 2
    if args.threads:
        torch.set_num_threads(args.threads)
    print(machine_header())
    auto = resolve_compute_dtype("auto")
    bf16 = auto.dtype == torch.bfloat16
    if not bf16:
        print(f"# ours bf16 skipped: {auto.reason}")
    print(
        f"{args.env}: batch {BATCH}, K-1 = {NEGATIVES}, H = {HISTORY}, H_future = {FUTURE}; "
        f"{args.trajectories} x {STEPS} stored steps; {args.rounds} rounds; "
        f"torch threads {torch.get_num_threads()}"
    )
    results = {
        encoder: measure(args.env, encoder, args.rounds, args.warmup, args.seed, args.trajectories, bf16)
        for encoder in args.encoders
    }
    print(f"{'encoder':<8} {'contender':<11} {'ms/step':>8} {'steps/s':>8}")
    for encoder, row in results.items():
        for name, ms in row.items():
            print(f"{encoder:<8} {name:<11} {ms:8.1f} {1e3 / ms:8.1f}")
    for encoder, row in results.items():
        bf16_ratio = f"  bf16: {row['plain fp32'] / row['ours bf16']:.3f}" if bf16 else ""
        print(f"ratio_vs_plain[{encoder}]={row['plain fp32'] / row['ours fp32']:.3f}{bf16_ratio}")
    default = "set" if "set" in results else next(iter(results))
    row = results[default]
    if bf16:
        print(f"ratio_bf16_vs_plain={row['plain fp32'] / row['ours bf16']:.3f}  ({default})")
    else:
        print(f"ratio_bf16_vs_plain skipped ({auto.reason})")
    print(f"ratio_vs_plain={row['plain fp32'] / row['ours fp32']:.3f}")


if __name__ == "__main__":
    main()
