"""One gradient step of Algorithm 1: our ``ContextModelUpdater`` against the same step in plain PyTorch,
with InfoNCE's negatives sampled (the paper's form, today's pipeline) and in-batch (the new form).

Every contender trains the same DOMINO model (HalfCheetah-m-d sizes by default: o = 17, a = 6, N = 2
contexts of m = 10; g_φ and h_w of the chosen ``--encoders`` architecture; the 4 × 200 Swish dynamics
with 3 heads, context at the input) on the same paper-sized batch (App. D.1: 128 anchors, K − 1 = 15
negatives, H = 10, H_future = 5), in Algorithm 1's order: an Adam step of the encoders on L_NCE
(floored cross terms, the recipes' default), then an Adam step of encoder and dynamics on L_pred.

* **sampled ours**: ``ContextModelUpdater.step(batch)`` with ``negatives="sampled"``: h_w on the K − 1
  segments of other settings drawn for each anchor, g_φ on its K − 1 other-episode histories. With
  everything the recipes get from it (the loss modules' tensordict plumbing, the diagnostics, the
  per-loss gradient norms, the non-finite checks).
* **in_batch ours**: the same with ``negatives="in_batch"``: the other anchors' positives and contexts
  are the negatives, so h_w encodes B segments and g_φ 2B histories. ``in_batch ours bf16`` (only where
  the CPU runs bf16 natively) adds ``compute_dtype="bfloat16"`` (``algo.compute_dtype``).
* **plain** (each form): a hand-written function on raw tensors, ``F.linear`` on a copy of the same
  parameters, the same losses written out (no tensordict, no modules, no diagnostics, no slot
  sharing), and two ``torch.optim.Adam``.

Before timing, the script checks that ours and plain compute the same losses from the same weights, in
each form. Each round draws one full batch (not timed; the in-batch contenders ignore its sampled
negatives) and times one step of every contender on it, interleaved; each reports the median. The
replay buffer holds 20 random trajectories of 200 steps (10 settings × 2 episodes, the size of the
paper's second iteration): a step's cost does not depend on the values (``--trajectories 10`` and
``100``: the buffer after the paper's first and last iteration; the sampled form's slot sharing finds
fewer repeats in a larger buffer). ``--profile`` first times each phase of a step (sampling, g_φ, h_w,
the InfoNCE math, backward, Adam) in both forms.

The last lines, for the recipes' default encoder (``set``), fp32: ``ratio_vs_plain=`` (plain ms / ours
ms, the lower of the two forms: 1.0 means our abstractions cost nothing) and ``ratio_vs_today=``
(sampled ours ms / in_batch ours ms: what the new form saves a step).

    python benchmarks/train_step.py            # ~3 min on the 2-core CPU
    python benchmarks/train_step.py --quick    # < 1 min
    python benchmarks/train_step.py --quick --encoders set --profile --loop   # the phases; prefetching
"""

from __future__ import annotations

import argparse
import statistics

import torch

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino import keys
from torchrl_domino.benchmarking.train_step import (
    BATCH,
    FORMS,
    FUTURE,
    HISTORY,
    NEGATIVES,
    STEPS,
    TRAJECTORIES,
    loop_ms,
    measure,
    paper_sampler,
    profile_phases,
    replay_buffer,
)
from torchrl_domino.utils.compute_dtype import resolve_compute_dtype
from torchrl_domino.utils.machine import machine_header


def print_loop(args: argparse.Namespace) -> None:
    """``--loop``: both forms, without and with prefetching, in alternating repeats; medians."""
    steps = 30 if args.quick else 100
    for encoder in args.encoders:
        times: dict[tuple[str, bool], list[float]] = {}
        for _ in range(3):
            for form in FORMS:
                for prefetch in (False, True):
                    ms = loop_ms(args.env, encoder, form, steps, args.seed, args.trajectories, prefetch)
                    times.setdefault((form, prefetch), []).append(ms)
        print(f"\n{steps} consecutive steps, sampling included, {encoder} encoder, median of 3 (ms a step):")
        for form in FORMS:
            plain, ahead = (statistics.median(times[form, p]) for p in (False, True))
            ratio = plain / ahead
            print(
                f"  {form:<9} sample, then step: {plain:6.1f}   prefetched: {ahead:6.1f}   ratio {ratio:.3f}"
            )


def print_profile(args: argparse.Namespace) -> None:
    for encoder in args.encoders:
        table = {
            form: profile_phases(
                args.env, encoder, form, args.rounds, args.warmup, args.seed, args.trajectories
            )
            for form in FORMS
        }
        print(f"\nphases of one step, {encoder} encoder, median ms ({args.rounds} rounds):")
        print(f"{'phase':<34}" + "".join(f"{form:>10}" for form in FORMS))
        for name in table["sampled"]:
            print(f"{name:<34}" + "".join(f"{table[form][name]:10.1f}" for form in FORMS))
        print(f"{'sum':<34}" + "".join(f"{sum(table[form].values()):10.1f}" for form in FORMS))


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
    parser.add_argument("--profile", action="store_true", help="also time each phase of a step, both forms")
    parser.add_argument(
        "--loop", action="store_true", help="also time consecutive steps with sampling, prefetched or not"
    )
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
        print(f"# in_batch ours bf16 skipped: {auto.reason}")
    print(
        f"{args.env}: batch {BATCH}, K-1 = {NEGATIVES}, H = {HISTORY}, H_future = {FUTURE}; "
        f"{args.trajectories} x {STEPS} stored steps; {args.rounds} rounds; "
        f"torch threads {torch.get_num_threads()}"
    )
    if args.profile:
        print_profile(args)
    if args.loop:
        print_loop(args)
    results = {
        encoder: measure(args.env, encoder, args.rounds, args.warmup, args.seed, args.trajectories, bf16)
        for encoder in args.encoders
    }
    print(f"{'encoder':<8} {'contender':<19} {'ms/step':>8} {'steps/s':>8}")
    for encoder, row in results.items():
        for name, ms in row.items():
            print(f"{encoder:<8} {name:<19} {ms:8.1f} {1e3 / ms:8.1f}")
    for encoder, row in results.items():
        for form in FORMS:
            print(f"ratio_vs_plain[{encoder}, {form}]={row[f'{form} plain'] / row[f'{form} ours']:.3f}")
        print(f"ratio_vs_today[{encoder}]={row['sampled ours'] / row['in_batch ours']:.3f}")
    default = "set" if "set" in results else next(iter(results))
    row = results[default]
    if bf16:
        ratio = row["in_batch ours"] / row["in_batch ours bf16"]
        print(f"ratio_bf16_vs_fp32={ratio:.3f}  ({default}, in_batch)")
    else:
        print(f"ratio_bf16_vs_fp32 skipped ({auto.reason})")
    worst = min(row[f"{form} plain"] / row[f"{form} ours"] for form in FORMS)
    print(f"ratio_vs_plain={worst:.3f}  ({default}, the lower of the two forms)")
    print(f"ratio_vs_today={row['sampled ours'] / row['in_batch ours']:.3f}  ({default}: sampled / in_batch)")


if __name__ == "__main__":
    main()
