"""A reproduction grid as one Hydra multirun, with committed summaries so it resumes on any machine.

The reproduction scripts (``benchmarks/reproduce_mb.py``, ``benchmarks/reproduce_ppo.py``) are presets of
:class:`Grid`: a recipe family, a budget, the default envs × methods × seeds. Running one is running

    python -m torchrl_domino.train -m recipe=<algo>_<m1>,<algo>_<m2> env=<e1>,<e2> seed=0,1,2 \
        budget=<budget> logger=csv progress=false hydra.sweep.dir=benchmarks/runs/<algo>_<budget>

on the launcher ``--launcher`` names (joblib here, submitit_slurm or ray elsewhere); the multirun skips
finished runs and resumes killed ones by itself. What this script adds is the committed tree: each
finished run's ``results.json`` (its overrides, source commit, evaluation history and wall-clock; no
checkpoint, no log) is copied to ``results/<algo>_<budget>/<env>/<method>/seed<seed>.json``, and before a
sweep starts every committed summary is put back into its run's directory, so on a fresh machine the
multirun skips what has been run anywhere. The table is then ``python -m
torchrl_domino.reporting.report`` of the committed tree.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from omegaconf import OmegaConf

from torchrl_domino.reporting.report import find_runs, report
from torchrl_domino.training.config.groups import CONFIG_NAME, RECIPES_DIR
from torchrl_domino.training.run.provenance import PACKAGE_DIR
from torchrl_domino.training.run.run_dir import multirun_subdir
from torchrl_domino.utils.machine import machine_header

ROOT = PACKAGE_DIR.parent  # the checkout: its results/ and benchmarks/runs/
RESULTS = ROOT / "results"
REPORTING = ("logger=csv", "progress=false")  # how the sweep's runs report: no wandb, no bars in logs


def _exclude_keys() -> list[str]:
    config = OmegaConf.load(RECIPES_DIR / f"{CONFIG_NAME}.yaml")
    return list(config.hydra.job.config.override_dirname.exclude_keys)


@dataclass(frozen=True)
class Grid:
    """The runs ``recipe=<algo>_<method> env=<env> budget=<budget> seed=<seed>``, as one multirun.

    Args:
        algo: the recipe family, ``mb`` or ``ppo``.
        budget: the default budget group option.
        methods, envs, seeds: the default grid.
    """

    algo: str
    budget: str
    methods: tuple[str, ...]
    envs: tuple[str, ...]
    seeds: tuple[int, ...]

    def job_overrides(self, env: str, method: str, seed: int, budget: str, extra: Sequence[str]) -> list[str]:
        """The task overrides Hydra gives this cell's run (what names its directory)."""
        return [
            f"recipe={self.algo}_{method}",
            f"env={env}",
            f"budget={budget}",
            f"seed={seed}",
            *REPORTING,
            *extra,
        ]

    def command(self, out: Path, envs, methods, seeds, budget: str, extra: Sequence[str], launcher: str,
                jobs: int | None) -> list[str]:  # fmt: skip
        launch = [f"hydra/launcher={launcher}"]
        if jobs is not None:
            launch.append(f"hydra.launcher.n_jobs={jobs}")
        return [
            sys.executable, "-m", "torchrl_domino.train", "-m",
            f"recipe={','.join(f'{self.algo}_{m}' for m in methods)}",
            f"env={','.join(envs)}", f"seed={','.join(map(str, seeds))}", f"budget={budget}",
            *REPORTING, *extra, f"hydra.sweep.dir={out}", *launch,
        ]  # fmt: skip

    def cells(self, out: Path, committed: Path, envs, methods, seeds, budget: str, extra: Sequence[str]):
        """``(run directory, committed summary)`` of every cell of the grid."""
        exclude = _exclude_keys()
        for seed in seeds:
            for env in envs:
                for method in methods:
                    name = multirun_subdir(self.job_overrides(env, method, seed, budget, extra), exclude)
                    yield out / name, committed / env / method / f"seed{seed}.json"

    def main(self, description: str, argv: Sequence[str] | None = None) -> None:
        """The command line of a reproduction script."""
        parser = argparse.ArgumentParser(description=description)
        parser.add_argument(
            "--budget", default=self.budget, help="budget group option (paper, medium, cpu, smoke)"
        )
        parser.add_argument("--out", type=Path, help="the sweep directory; default: benchmarks/runs/<name>")
        parser.add_argument("--name", help="the sweep's name; default: <algo>_<budget>")
        parser.add_argument("--results", type=Path, default=RESULTS, help="the committed summaries' root")
        parser.add_argument("--envs", nargs="+", default=list(self.envs))
        parser.add_argument("--methods", nargs="+", default=list(self.methods))
        parser.add_argument("--seeds", nargs="+", type=int, default=list(self.seeds))
        parser.add_argument(
            "--launcher", default="joblib", help="hydra/launcher: joblib, submitit_slurm, ray, ..."
        )
        parser.add_argument("--jobs", type=int, help="joblib: runs side by side (default: one per core)")
        parser.add_argument("--table-only", action="store_true", help="the table of what has finished")
        parser.add_argument(
            "overrides", nargs="*", help="overrides for every run: loss.cross_estimator=paper"
        )
        args = parser.parse_args(argv)
        print(machine_header())  # each run records its own machine in its results.json
        if args.jobs is not None and args.jobs < 1:
            parser.error(f"--jobs must be at least 1, got {args.jobs}")
        name = args.name or f"{self.algo}_{args.budget}"
        out = (args.out or ROOT / "benchmarks" / "runs" / name).resolve()
        committed = args.results / name
        grid = (args.envs, args.methods, args.seeds, args.budget, args.overrides)
        cells = list(self.cells(out, committed, *grid))
        if not args.table_only:
            for run_dir, summary in cells:  # what ran anywhere is not run again
                if summary.is_file() and not (run_dir / "results.json").is_file():
                    run_dir.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(summary, run_dir / "results.json")
            command = self.command(out, *grid[:3], args.budget, args.overrides, args.launcher, args.jobs)
            print(" ".join(command), flush=True)
            done = subprocess.run(command, cwd=ROOT)
            if done.returncode != 0:
                print(f"the sweep ended with exit {done.returncode}; finished runs are kept", file=sys.stderr)
        for run_dir, summary in cells:
            if (run_dir / "results.json").is_file() and not summary.is_file():
                summary.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(run_dir / "results.json", summary)
        runs = find_runs([committed]) if committed.is_dir() else []
        print(report(runs) if runs else f"no finished run under {committed} yet")
