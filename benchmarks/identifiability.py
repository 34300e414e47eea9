"""What does each method's context know about the confounders, and what is it worth on unseen settings?

For each env and method: train the preset's encoder and dynamics on random-action episodes of *train*
settings with ContextModelUpdater (Algorithm 1's update, what the recipes run), then measure on
held-out episodes:

* **probe R²** from the context to each confounder: a ridge probe and a small MLP probe, fitted on the
  training episodes' contexts, scored on held-out episodes of train settings and on episodes of *test*
  settings (extrapolation, the point of the paper). A crippled leg or joint gets a classifier's accuracy
  instead (train settings only: its test values are classes never seen in training);
* for N ≥ 2 heads, the **per-head × confounder ridge R² matrix** and a **disentanglement score**: per
  confounder, the gap between its best and its second-best head;
* **test-setting prediction MSE** of the trained dynamics, 1-step and 5-step (open loop, real actions,
  c_t fixed), with the first H steps of an episode (masked histories) reported apart.

Methods: ``domino`` (the preset's defaults), ``domino_paper`` (``cross_estimator=paper``, Eq. 8 as
written), ``domino_club`` (``cross_estimator=club``), ``mino``, ``tmcl``, ``cadm``, ``oracle`` (the true
confounders), ``none`` (no context), ``untrained`` (DOMINO's encoder before training) and
``supervised`` (the same encoder architecture trained on the true confounders, the reference its
unsupervised figures sit under). ``--encoders mlp set`` runs every learned method with the paper's flat
encoder and with the set encoder.

Each finished (env, method, encoder, steps, seed) writes ``results/identifiability/<env>/<method>-
<encoder>-<steps>/seed<k>.json``; a rerun skips what exists, so a sweep resumes anywhere, and
``--report`` prints the tables from the committed files alone. The run ends with four lines over
every env of the run (continuous confounders only), for the default ``domino`` at its longest training
(12000 steps by default: the budget where Pendulum's mass can be read), seeds averaged:

* ``min_r2_train=``: the lowest best-probe R² over the confounders, on held-out train-setting episodes;
* ``min_gap_closed=``: the smallest fraction of the none → oracle gap in test 5-step MSE it closes
  (none and oracle at the same number of steps);
* ``min_disentanglement=``: per confounder, the gap between the best head's ridge R² and the next
  head's (held-out train settings); the smallest over confounders and envs. 1 is one head per
  confounder, 0 two heads reading it alike;
* ``min_disentanglement_factored=``: the same gap for ``domino_factored`` (factor-sharing positives).

    python benchmarks/identifiability.py --quick                       # minutes: a check, not a result
    python benchmarks/identifiability.py                               # 4 envs x 10 methods, a day
    python benchmarks/identifiability.py --envs pendulum_m_l --methods domino none oracle --steps 1000 3000
    python benchmarks/identifiability.py --report                      # tables from results/ only
    python benchmarks/identifiability.py --report --spread --seeds 0 1 2 # and mean ± std over the seeds
    python benchmarks/identifiability.py --envs pendulum_m_l --methods domino --encoders set --steps 3000 \
        --variants "" infonce_weight=0.1 history_len=30 min_history=10 episodes_per_setting=1

``--variants`` runs each method again with options changed (each variant its own run directory,
``<method>-<encoder>-<steps>-<option>=<value>``): the train data's ``episodes_per_setting`` (1: every
setting once, so I(c; T)'s positives come from the anchor's own episode), the sampler's ``min_history``
(10: the paper's anchors, never a masked history) and ``num_negatives`` (K − 1, 15: the paper's; it sets
the sampled InfoNCE's ceiling log K), the encoder's ``history_len`` (the pooling span), and
the loss's ``infonce_weight``, ``prediction_weight``, temperatures, ``negatives``, ``cross_estimator``
and ``cross_weight``. An option runs only with the
methods it means something for; ``''`` is the presets' defaults, the only runs the summary lines use.

Data (default): 120 train-setting episodes of 100 steps, two per drawn setting; 40 held-out episodes
of train settings and 40 of test settings. ``--quick``: 40 / 16 / 16 episodes of 60 steps, 200 steps.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino.analysis.identifiability import (
    DEFAULT_ENVS,
    EPISODES_PER_SETTING,
    METHODS,
    RESULTS,
    VARIANT_OPTIONS,
    Budget,
    collect,
    env_id_of,
    parse_variant,
    planned_runs,
    report,
    result_path,
    run_one,
    spread_table,
)
from torchrl_domino.utils.machine import machine_header, machine_info


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=list(DEFAULT_ENVS), help="recipe env names")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--encoders", nargs="+", default=["set", "mlp"], choices=["mlp", "set"])
    parser.add_argument(
        "--steps", nargs="+", type=int, default=[3000, 12000], help="training budgets (the longest: summary)"
    )
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument(
        "--variants",
        nargs="+",
        default=[""],
        help="option sets, e.g. '' 'infonce_weight=0.3' 'history_len=30' ('' = the presets' defaults); "
        f"options: {', '.join(VARIANT_OPTIONS)}",
    )
    parser.add_argument("--quick", action="store_true", help="small data, 200 steps: checks that it runs")
    parser.add_argument("--report", action="store_true", help="only print the tables of results/")
    parser.add_argument(
        "--spread", action="store_true", help="also print mean ± std over seeds, per-head gaps and I(c_i; T)"
    )
    parser.add_argument("--results", type=Path, default=RESULTS, help="where the per-run JSON files go")
    args = parser.parse_args()
    args.variants = [parse_variant(text) for text in args.variants]
    print(machine_header())
    root = args.results
    for env in args.envs:
        env_id_of(env)  # a bad env name fails here, with the list of names, before any work
    budget = Budget(40, 16, 60) if args.quick else Budget(120, 40, 100)
    if args.quick:  # kept apart: a check that it runs, never a result
        args.steps = [200]
        root = root / "quick"
    if not args.report:
        data_cache: dict[tuple[str, int, int], dict] = {}
        for run in planned_runs(args):
            path = result_path(root, run)
            if path.is_file():
                continue
            episodes_per_setting = int(run.variant.get("episodes_per_setting", EPISODES_PER_SETTING))
            data_key = (run.env, run.seed, episodes_per_setting)
            if data_key not in data_cache:  # one data set in memory at a time
                data_cache = {data_key: collect(env_id_of(run.env), budget, run.seed, episodes_per_setting)}
            result = {**run_one(run, budget, data_cache[data_key]), "machine": machine_info()}
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(result, indent=1))
            print(f"{path.parent.relative_to(root)} seed {run.seed}: {result['seconds']:.0f} s", flush=True)
    results = []
    for run in planned_runs(args):
        path = result_path(root, run)
        if path.is_file():
            results.append(json.loads(path.read_text()))
    if args.spread:
        print("\n".join(spread_table(results)))
    print("\n".join(report(results)))


if __name__ == "__main__":
    main()
