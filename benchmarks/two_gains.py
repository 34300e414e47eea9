"""Can a cross estimator decompose the context at all? Two independent gains, two heads, no env.

The system: a 2-D state, ``s' = s + g ⊙ a`` with actions in [0.5, 1] and a gain pair ``g`` drawn per
setting from [0.5, 2]², two independent confounders that a history of 10 transitions reads exactly.
A two-head context encoder and its trajectory encoder are trained with :class:`DecomposedInfoNCELoss`
alone (Eq. 6, no dynamics) on fresh batches of 128 anchors from 256 settings; then a ridge probe from
each head alone to each gain is scored on held-out histories of new gains. Disentangled heads give
one R² ≥ 0.9 and one ≤ 0.2 per row and per column.

It isolates what the environments cannot: whether a failure is the estimator's (it cannot see the
dependence) or the objective's (independence is reached, and one head carries everything while the
other carries nothing). For independent confounders ``I(g₁, g₂; T) ≥ I(g₁; T) + I(g₂; T)``, so
``Σ_i I(c_i; T)`` scores that collapse at least as high as the split, unless each head's InfoNCE
estimate is held under its ceiling ``log K``: the grid runs K = 2 (one sampled negative), K = 16 (the
paper's 15) and in-batch negatives (ceiling ≈ log 128). The ``split`` rows are the reference: an encoder
built split by gain, no cross term, so its I(c_i; T) are what Eq. 6 pays the split.

    python benchmarks/two_gains.py                 # the grid below, ~6 min on 2 cores
    python benchmarks/two_gains.py --rows cca:sampled:1 none:sampled:1 --steps 1500
    python benchmarks/two_gains.py --context-dim 2 --rows none:sampled:15 cca:sampled:15   # smaller heads
    python benchmarks/two_gains.py --rows none:sampled:15:1:setting_grid none:sampled:15:1:shared_factor

A fifth field picks InfoNCE's positives: ``setting`` (the paper's; gains drawn uniformly), ``setting_grid``
(the same on a 16 × 16 grid of gain values) or ``shared_factor`` (``domino_factored``'s rule on that grid:
head i's positive shares gain i's value with the anchor and differs in the other, its negatives differ
in gain i; :mod:`torchrl_domino.data.shared_factors`).

The last line, ``best_gap=``, is the best row's smallest per-gain gap between the head that reads a
gain best and the other head (1: perfectly decomposed).
"""

from __future__ import annotations

import argparse

from torchrl_domino.analysis.two_gains import CONTEXT_DIM, DEFAULT_ROWS, SPLIT, Row, gap, train_two_heads
from torchrl_domino.objectives.cross_estimators import check_cross_estimator
from torchrl_domino.objectives.infonce import check_negatives
from torchrl_domino.utils.machine import machine_header


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--rows", nargs="+", default=list(DEFAULT_ROWS), help="estimator:negatives:K-1[:w[:positives]]"
    )
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--context-dim", type=int, default=CONTEXT_DIM, help="m, each head's size")
    args = parser.parse_args()
    rows = [Row.parse(text) for text in args.rows]
    for row in rows:  # a bad name fails here, in one line, before any training
        try:
            if row.estimator != SPLIT:
                check_cross_estimator(row.estimator)
            check_negatives(row.negatives)
        except ValueError as error:
            raise SystemExit(f"error: row {row}: {error}") from None
    print(machine_header())
    print("| row | head 0: g₁ / g₂ | head 1: g₁ / g₂ | I(c_i; T) per head | log K | cross | gap | s |")
    print("|---|---|---|---|---|---|---|---|")
    gaps = []
    for row in rows:
        trained = train_two_heads(row, args.steps, args.seed, args.context_dim)
        m = trained.per_head.tolist()
        gaps.append(gap(trained.per_head))
        print(
            f"| {row} | {m[0][0]:.2f} / {m[0][1]:.2f} | {m[1][0]:.2f} / {m[1][1]:.2f} | "
            f"{trained.trajectory[0]:.2f}, {trained.trajectory[1]:.2f} | {trained.log_k:.2f} | "
            f"{trained.cross:.3f} | {gaps[-1]:.2f} | {trained.seconds:.0f} |",
            flush=True,
        )
    print(f"best_gap={max(gaps):.3f}")


if __name__ == "__main__":
    main()
