"""Return per model evaluation: CEM, iCEM and mbrl-lib's optimisers on fixed trained checkpoints (issue 47).

Each planner variant (:data:`torchrl_domino.analysis.planner_quality.VARIANTS`: CEM at the paper's
200 × 5 and at smaller populations, iCEM at several budgets, mbrl-lib's ``ICEMOptimizer`` and
``MPPIOptimizer`` where mbrl-lib is installed) acts through a trained run's model in the real env: 8
train and 8 test settings, one episode each per evaluation seed, the same initial states for every
variant. Per variant it prints the mean return ± standard error, the model evaluations per action and
the planner's ms per action; per run, ``evals_ratio_at_equal_return[<run>]=`` (CEM 200 × 5's
evaluations over those of the cheapest variant within one standard error of its return, and which).
``--particles`` plays an ensemble run's particle counts instead (CEM 200 × 5 with 1 particle, the
members' mean; E on the members' means; E and 20 sampled, 20 the reference).
Then, on the first run's model at B = 1, our iCEM against mbrl-lib's at equal settings, one call at a
time, interleaved: ``icem_speed_ratio_vs_mbrl=`` (mbrl's ms per call / ours). The last line is
``evals_ratio_at_equal_return=`` (the lowest over the HalfCheetah runs).

The checkpoints: run directories passed with ``--runs``, else the HalfCheetah-m-d oracle and no-context
runs of ``benchmarks/oracle_margin.py --cells paper_optim`` (seed 0) and a Pendulum-m-l no-context run at
``budget=medium`` that ``--make`` trains (≈ 6 min on 2 cores) into ``benchmarks/runs/planner_quality/``.
Summaries go to ``results/planner_quality/<env>/<run>.json``.

mbrl-lib is an optional extra of this benchmark only, installed without its pins (hydra-core 1.0.3 and
gymnasium 0.26.3 would replace the project's): ``pip install --no-deps mbrl==0.2.0 termcolor``.

    python benchmarks/planner_quality.py --make                     # train the Pendulum model first
    python benchmarks/planner_quality.py                            # every variant on the default runs
    python benchmarks/planner_quality.py --runs RUN_DIR --variants cem-200x5 icem-50x4 --seeds 0 1
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from torchrl_domino.analysis.collecting import choose_settings
from torchrl_domino.analysis.loading import AnalysisError, load_run
from torchrl_domino.analysis.planner_quality import (
    EXTERNAL,
    REFERENCE,
    VARIANTS,
    QualityRow,
    evals_ratio_at_equal_return,
    particle_variants,
    play_variant,
    variant_planner,
)
from torchrl_domino.utils.machine import machine_header

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "benchmarks" / "runs"
PENDULUM = RUNS / "planner_quality" / "pendulum_m_l_mb_none_medium_seed0"
DEFAULT_RUNS = (
    RUNS / "mb_paper_optim" / "budget=paper_optim,env=halfcheetah_m_d,recipe=mb_oracle,seed=0",
    RUNS / "mb_paper_optim" / "budget=paper_optim,env=halfcheetah_m_d,recipe=mb_none,seed=0",
    PENDULUM,
)
MAKE_PENDULUM = ["recipe=mb_none", "env=pendulum_m_l", "budget=medium", "seed=0", "logger=csv"]


def make_pendulum() -> None:
    command = [sys.executable, "-m", "torchrl_domino.train", *MAKE_PENDULUM, f"hydra.run.dir={PENDULUM}"]
    print(" ".join(command), flush=True)
    subprocess.run(command, cwd=ROOT, check=True)


def mbrl_available() -> bool:
    try:
        import mbrl.planning  # noqa: F401
    except ImportError:
        return False
    return True


def print_rows(rows: list[QualityRow]) -> None:
    print(f"{'variant':<18} {'return':>16} {'train':>9} {'test':>9} {'evals/action':>13} {'ms/action':>10}")
    for row in rows:
        print(
            f"{row.variant:<18} {row.mean:8.1f} ± {row.sem:5.1f} {row.split_mean('train'):9.1f} "
            f"{row.split_mean('test'):9.1f} {row.evaluations_per_action:13d} {row.ms_per_action:10.2f}"
        )


def speed_vs_mbrl(run, calls: int = 12) -> float:
    """ms per call of mbrl-lib's ICEM over ours at equal settings (icem-100x3), B = 1, interleaved."""
    ours_variant = next(v for v in VARIANTS if v.name == "icem-100x3")
    mbrl_variant = next(v for v in VARIANTS if v.name == "mbrl-icem-100x3")
    planners = {"ours": variant_planner(run, ours_variant), "mbrl": variant_planner(run, mbrl_variant)}
    env = run.evaluation_env(choose_settings(run.info.confounder_space, 1, 1)["train"])
    try:
        state = env.reset()
    finally:
        env.close()
    td = TensorDict({key: state.get(key) for key in planners["ours"].in_keys}, state.batch_size)
    times: dict[str, list[float]] = {name: [] for name in planners}
    with torch.no_grad():
        for _ in range(calls):
            for name, planner in planners.items():
                start = time.perf_counter()
                planner(td.clone())
                times[name].append(time.perf_counter() - start)
    ours, mbrl = (statistics.median(times[n][2:]) for n in ("ours", "mbrl"))
    print(f"B=1 icem-100x3: ours {ours * 1e3:.1f} ms/call, mbrl-lib {mbrl * 1e3:.1f} ms/call")
    return mbrl / ours


def saved_rows(path: Path, seeds: list[int]) -> list[QualityRow]:
    """The rows a run's summary already holds for these seeds (none if it has other seeds or is absent)."""
    if not path.is_file():
        return []
    saved = json.loads(path.read_text())
    if saved.get("seeds") != list(seeds):
        return []
    fields = ("variant", "returns", "splits", "evaluations_per_action", "ms_per_action")
    return [
        QualityRow(*(tuple(r[f]) if f in ("returns", "splits") else r[f] for f in fields))
        for r in saved["rows"]
    ]


def save_rows(path: Path, run, seeds: list[int], rows: list[QualityRow]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({
        "run": path.stem, "env_id": run.info.env_id, "method": run.method, "seeds": list(seeds),
        "machine": machine_header(), "episode_len": run.env_factory.episode_len,
        "rows": [{"variant": r.variant, "returns": r.returns, "splits": r.splits,
                  "evaluations_per_action": r.evaluations_per_action, "ms_per_action": r.ms_per_action}
                 for r in rows],
    }, indent=1) + "\n")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", type=Path, default=None)
    parser.add_argument("--variants", nargs="+", default=None, help="names of VARIANTS (default: all)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    parser.add_argument("--train-settings", type=int, default=8)
    parser.add_argument("--test-settings", type=int, default=8)
    parser.add_argument("--make", action="store_true", help="train the Pendulum model first if missing")
    parser.add_argument(
        "--particles", action="store_true",
        help="on ensemble runs: CEM 200x5 with 1, E (on the members' means), E and 20 particles instead",
    )  # fmt: skip
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "planner_quality")
    args = parser.parse_args()
    names = [v.name for v in VARIANTS]
    for name in args.variants or ():
        if name not in names:
            parser.error(f"--variants {name} is not a variant; choose from {', '.join(names)}")
    variants = [v for v in VARIANTS if args.variants is None or v.name in args.variants]
    if REFERENCE not in variants:
        variants.insert(0, REFERENCE)
    if not mbrl_available():
        skipped = [v.name for v in variants if v.external in EXTERNAL]
        if skipped:
            print(f"# mbrl-lib is not installed: {', '.join(skipped)} skipped "
                  "(pip install --no-deps mbrl==0.2.0 termcolor)")  # fmt: skip
        variants = [v for v in variants if v.external is None]
    if args.make and not (PENDULUM / ".hydra").exists():
        make_pendulum()
    run_dirs = args.runs or [d for d in DEFAULT_RUNS if (d / ".hydra").exists()]
    if not run_dirs:
        parser.error("no run directories: pass --runs, or train the defaults (see the docstring)")
    print(machine_header())
    print(f"settings: {args.train_settings} train + {args.test_settings} test, seeds {args.seeds}")
    ratios: dict[str, tuple[float, str, str]] = {}
    first = None
    for run_dir in run_dirs:
        try:
            run = load_run(run_dir)
        except AnalysisError as error:
            sys.exit(f"error: {error}")
        first = first or run_dir
        settings = choose_settings(run.info.confounder_space, args.train_settings, args.test_settings)
        print(f"\n{run_dir.name}: {run.describe()}, {run.env_factory.episode_len}-step episodes")
        reference = REFERENCE.name
        if args.particles:
            members = run.dynamics.ensemble_size
            if members < 2:
                sys.exit(f"error: --particles needs an ensemble; {run_dir} has ensemble_size={members}")
            variants = list(particle_variants(members))
            reference = variants[-1].name  # 20 sampled particles, as the official code plans
        out = args.out / run.info.env_id.split("/")[-1] / f"{run_dir.name}.json"
        rows = saved_rows(out, args.seeds)  # a killed benchmark goes on where it stopped
        for variant in variants:
            if any(row.variant == variant.name for row in rows):
                print(
                    f"  {variant.name}: {next(r.mean for r in rows if r.variant == variant.name):.1f} (saved)"
                )
                continue
            start = time.perf_counter()
            rows.append(play_variant(run, variant, settings, args.seeds))
            print(f"  {variant.name}: {rows[-1].mean:.1f} ({time.perf_counter() - start:.0f} s)", flush=True)
            save_rows(out, run, args.seeds, rows)  # after every variant
        rows = [row for row in rows if row.variant in {v.name for v in variants}]
        print_rows(rows)
        ratio, cheapest = evals_ratio_at_equal_return(rows, reference)
        ratios[run_dir.name] = (ratio, cheapest, run.info.env_id)
        print(f"evals_ratio_at_equal_return[{run_dir.name}]={ratio:.2f}  ({cheapest})")
        print(f"wrote {out.relative_to(ROOT) if out.is_relative_to(ROOT) else out}")
        run.close()
    if mbrl_available() and first is not None:
        run = load_run(first)
        print(f"icem_speed_ratio_vs_mbrl={speed_vs_mbrl(run):.2f}  (mbrl-lib ms per call / ours)")
        run.close()
    cheetah = [r for r, _, env in ratios.values() if "HalfCheetah" in env]
    lowest = min(cheetah or [r for r, _, _ in ratios.values()])
    print(f"evals_ratio_at_equal_return={lowest:.2f}  (the lowest over the HalfCheetah runs, else all)")


if __name__ == "__main__":
    main()
