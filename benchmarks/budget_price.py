"""The price of a model-based budget per env: planner calls, model rows, FLOPs, gradient steps, and hours.

For each env and budget (default: ``paper`` and ``official`` on HalfCheetah-m-d), the counts come from
the composed recipe (:mod:`torchrl_domino.analysis.budget_price`); the times are measured here, on the
run's own planner and updater (``recipe=mb_<method>``, random weights, normalisers fitted on
random-action episodes):

* a planner call at B = 1 and B = 2 envs of the run's own env, reset (median of ``--calls`` after a
  warm-up call), extrapolated linearly to each phase's B: ``t(B) = t(1) + (B − 1)·(t(2) − t(1))``;
* a gradient step of the run's updater on its own sampler's batches (median of ``--steps``).

Hours = Σ over the phases of calls × t(B), plus gradient steps × the step's time. Env stepping is left
out (MuJoCo at ~30 µs a step is < 1 % of a planned step). The GPU column is an estimate, not a
measurement: the FLOPs of the one-member path at ``--gpu-tflops`` sustained (default 100 TFLOP/s, a
tenth of an H100's dense bf16 peak: these are 200-wide MLPs). The last line is
``official_over_paper=<the planning hours' ratio>``.

    python benchmarks/budget_price.py                                    # HalfCheetah, paper vs official
    python benchmarks/budget_price.py --envs halfcheetah_m_d hopper_m_d pendulum_m_l --method oracle
    python benchmarks/budget_price.py --budgets paper official paper_long_episodes --out price.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import torch
from omegaconf import DictConfig

from torchrl_domino.analysis.budget_price import BudgetCounts, budget_counts
from torchrl_domino.analysis.probing import collect_random_episodes
from torchrl_domino.train import build_trainer
from torchrl_domino.training.config.checks import ConfigError, compose_config, group_options
from torchrl_domino.training.envs import evaluation_settings
from torchrl_domino.training.normalizers import fit_normalizers
from torchrl_domino.training.weight_decay import linear_weights
from torchrl_domino.utils.machine import machine_header, machine_info


def median_seconds(fn, repeats: int) -> float:
    fn()  # warm-up: first-call allocations, lazy inits
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def planner_call_seconds(trainer, batch: int, repeats: int) -> float:
    """One MPC step of ``batch`` envs just reset, through the run's planner."""
    env = trainer.env_factory.planning_env(batch, "train")
    env.set_seed(0)
    state = env.reset()
    planner = trainer.planner

    def call() -> None:
        planner.reset_plans()
        with torch.no_grad():
            planner(state.clone())

    seconds = median_seconds(call, repeats)
    env.close()
    return seconds


def update_step_seconds(trainer, cfg: DictConfig, repeats: int) -> float:
    """A gradient step of the run's updater on its sampler, over random-action episodes."""
    episodes = 2 * max(cfg.algo.episodes_per_setting, 2)
    data = collect_random_episodes(
        cfg.env.env_id,
        episodes,
        min(cfg.env.episode_len, 200),
        episodes_per_setting=cfg.algo.episodes_per_setting,
    )
    trainer.buffer.extend(data)
    fit_normalizers(trainer.model, data, cfg.env.history_len)
    return median_seconds(lambda: trainer.updater.step(trainer.sampler.sample()), repeats)


def price(env: str, budget: str, method: str, calls: int, steps: int) -> dict:
    cfg = compose_config(
        [f"recipe=mb_{method}", f"env={env}", f"budget={budget}", "logger=none", "progress=false"]
    )
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = build_trainer(cfg, Path(run_dir))
        try:
            space = trainer.info.confounder_space
            shapes = [(int(w.shape[-1]), int(w.shape[-2])) for w in linear_weights(trainer.model.dynamics)]
            counts = budget_counts(
                cfg,
                len(evaluation_settings(space, "train", None)),
                len(evaluation_settings(space, "test", None)),
                shapes,
            )
            one, two = (planner_call_seconds(trainer, b, calls) for b in (1, 2))
            step = update_step_seconds(trainer, cfg, steps)
        finally:
            trainer.close()
    return {"env": env, "budget": budget, "method": method, "counts": counts, "call_1": one, "call_2": two,
            "step": step}  # fmt: skip


def planning_hours(row: dict) -> float:
    counts: BudgetCounts = row["counts"]
    marginal = max(row["call_2"] - row["call_1"], 0.0)
    seconds = sum(p.calls * (row["call_1"] + (p.batch - 1) * marginal) for p in counts.phases)
    return seconds / 3600


def print_table(rows: list[dict], gpu_tflops: float) -> None:
    header = (
        "| env | budget | env steps | planned steps | model rows | every-member rows (before) | planning "
        "TFLOP (one member a particle / every member) | call B=1 / B=2 (s) | planning h | gradient steps "
        "| step (ms) | training h "
        "| total h (CPU) | GPU h (estimate) |"
    )
    print(header)
    print("|" + "---|" * header.count(" | ") + "---|")
    for row in rows:
        c: BudgetCounts = row["counts"]
        plan_h = planning_hours(row)
        train_h = c.gradient_steps * row["step"] / 3600
        gpu_h = c.planning_flops / (gpu_tflops * 1e12) / 3600
        tflop = f"{c.planning_flops / 1e12:,.0f} / {c.planning_flops_every_member / 1e12:,.0f}"
        print(
            f"| {row['env']} | {row['budget']} | {c.env_steps:,} | {c.planned_env_steps:,} "
            f"| {c.model_rows:.3g} | {c.every_member_rows:.3g} | {tflop} "
            f"| {row['call_1']:.3f} / {row['call_2']:.3f} | {plan_h:.1f} | {c.gradient_steps:,} "
            f"| {row['step'] * 1e3:.0f} | {train_h:.1f} | {plan_h + train_h:.1f} | {gpu_h:.3f} |"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=["halfcheetah_m_d"])
    parser.add_argument("--budgets", nargs="+", default=["paper", "official"])
    parser.add_argument("--method", default="none", help="the recipe mb_<method> whose planner is timed")
    parser.add_argument("--calls", type=int, default=2, help="timed planner calls per batch size")
    parser.add_argument("--steps", type=int, default=5, help="timed gradient steps")
    parser.add_argument(
        "--gpu-tflops", type=float, default=100.0, help="sustained TFLOP/s of the GPU estimate"
    )
    parser.add_argument("--out", type=Path, help="a JSON file for the rows and the machine")
    args = parser.parse_args()
    for name, value in (("calls", args.calls), ("steps", args.steps)):
        if value < 1:
            parser.error(f"--{name}={value} must be at least 1")
    envs, budgets = group_options("env"), group_options("budget")
    for env in args.envs:
        if env not in envs:
            parser.error(f"--envs {env} is not an env option; choose from {', '.join(envs)}")
    for budget in args.budgets:
        if f"mb_{budget}" not in group_options("algo_budget"):
            parser.error(f"--budgets {budget} is not a model-based budget; choose from {', '.join(budgets)}")
    print(machine_header())
    rows = []
    for env in args.envs:
        for budget in args.budgets:
            try:
                rows.append(price(env, budget, args.method, args.calls, args.steps))
            except (ConfigError, ValueError) as error:
                parser.error(f"{env} at budget={budget}: {error}")
            print(f"priced {env} at budget={budget}", flush=True)
    print_table(rows, args.gpu_tflops)
    if args.out:
        serial = [
            {**row, "counts": row["counts"].as_dict(), "planning_hours": planning_hours(row)} for row in rows
        ]
        args.out.write_text(json.dumps({"machine": machine_info(), "rows": serial}, indent=2))
    by_key = {(r["env"], r["budget"]): planning_hours(r) for r in rows}
    env = args.envs[0]
    if (env, "paper") in by_key and (env, "official") in by_key:
        ratio = by_key[(env, "official")] / by_key[(env, "paper")]
        print(f"official_over_paper={ratio:.0f}  ({env}, planning hours)")


if __name__ == "__main__":
    main()
