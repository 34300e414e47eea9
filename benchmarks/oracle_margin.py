"""The oracle-margin ablation on HalfCheetah-m-d: the oracle against no context, from ``budget=paper``
with one official ingredient at a time (issue 46; docs/recipes.md, "budget=official").

Every cell is a model-based budget; its runs are the sweep ``reproduce_mb.py --budget <cell> --methods
oracle none``, whose finished summaries are committed under ``results/mb_<cell>/``:

    python benchmarks/oracle_margin.py --cells paper_optim --seeds 0   # run one cell's pair, then the table
    python benchmarks/oracle_margin.py --table-only                    # the table from results/ alone
    python benchmarks/oracle_margin.py --table-only --update docs/results.md   # and into its block there

The table (:mod:`torchrl_domino.analysis.oracle_margin`) gives each cell's mean return per step on
test and train, the oracle's margin with Welch's p, and the runs' wall-clock and machines.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from torchrl_domino.analysis.oracle_margin import CEILING_OF, CELLS, margin_rows, margin_table, with_table
from torchrl_domino.training.config.checks import group_options
from torchrl_domino.utils.machine import machine_header

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="halfcheetah_m_d")
    parser.add_argument("--cells", nargs="+", default=[], help=f"cells to run: {', '.join(CELLS)}")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--jobs", type=int, default=2, help="runs side by side")
    parser.add_argument("--table-only", action="store_true")
    parser.add_argument("--update", type=Path, help="write the table into this file's oracle-margin block")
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
    table = margin_table(margin_rows(ROOT / "results", budgets, args.env, CEILING_OF), CELLS)
    print(table)
    if args.update:
        args.update.write_text(with_table(args.update.read_text(), table))
        print(f"updated {args.update}")


if __name__ == "__main__":
    main()
