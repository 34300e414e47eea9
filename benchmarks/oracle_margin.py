"""The oracle-margin ablation on HalfCheetah-m-d: the oracle against no context, from ``budget=paper``
with one official ingredient at a time (issue 46; docs/recipes.md, "budget=official").

Every cell is a model-based budget; its runs are the sweep ``reproduce_mb.py --budget <cell> --methods
oracle none``, whose finished summaries are committed under ``results/mb_<cell>/``:

    python benchmarks/oracle_margin.py --cells paper_optim --seeds 0   # run one cell's pair, then the table
    python benchmarks/oracle_margin.py --table-only                    # the table from results/ alone

The table (:mod:`torchrl_domino.analysis.oracle_margin`) gives each cell's mean return per step on
test and train, the oracle's margin with Welch's p, and the runs' wall-clock and machines.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from torchrl_domino.analysis.oracle_margin import margin_rows, margin_table
from torchrl_domino.machine import machine_header
from torchrl_domino.training.config_checks import group_options

ROOT = Path(__file__).resolve().parents[1]
CELLS = {  # budget -> what it adds to the appendix's budget (its YAML in recipes/algo_budget/mb_<cell>.yaml)
    "paper": "the appendix's text (baseline)",
    "paper_optim": "(a) Adam 1e-3, batches of 256, per-layer weight decay",
    "paper_long_episodes": "(c) 1000-step episodes, the same 20,000 env steps",
    "paper_body_mass": "(d) mass scales body_mass only",
}

# Cells whose ceiling is another budget's: the same physics, CEM sizes and 200-step evaluation episodes.
CEILING_OF = {"paper_optim": "paper", "paper_long_episodes": "paper"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="halfcheetah_m_d")
    parser.add_argument("--cells", nargs="+", default=[], help=f"cells to run: {', '.join(CELLS)}")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--jobs", type=int, default=2, help="runs side by side")
    parser.add_argument("--table-only", action="store_true")
    args = parser.parse_args()
    model_based = [o.removeprefix("mb_") for o in group_options("algo_budget") if o.startswith("mb_")]
    for cell in args.cells:
        if cell not in model_based:
            parser.error(f"--cells {cell} is not a model-based budget; choose from {', '.join(model_based)}")
    print(machine_header())
    if not args.table_only:
        for cell in args.cells:
            command = [
                sys.executable, str(ROOT / "benchmarks" / "reproduce_mb.py"), "--budget", cell,
                "--envs", args.env, "--methods", "oracle", "none", "--seeds", *map(str, args.seeds),
                "--jobs", str(args.jobs),
            ]  # fmt: skip
            print(" ".join(command), flush=True)
            subprocess.run(command, cwd=ROOT, check=False)
    budgets = [*CELLS, *(c for c in args.cells if c not in CELLS)]
    print(margin_table(margin_rows(ROOT / "results", budgets, args.env, CEILING_OF), CELLS))


if __name__ == "__main__":
    main()
