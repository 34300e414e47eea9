"""Model-based reproduction: DOMINO vs MINO vs T-MCL vs no context, under the oracle ceiling.

Runs ``python -m torchrl_domino.train recipe=mb_<method> env=<env> budget=<budget> seed=<seed>`` for every
combination, one run at a time, each in ``benchmarks/runs/mb_<budget>/<env>/<method>/seed<seed>``, and
resumes a stopped sweep (see ``sweep.py``). Each finished run's summary goes to the committed
``results/mb_<budget>/<env>/<method>/seed<seed>.json``, so a sweep also resumes on a fresh machine.
Then it prints the mean ± std (over seeds) of the last evaluation's test and train return and
prediction errors, with the wall-clock time per run, as a markdown table (also written to
``<out>/table.md``).

    python benchmarks/reproduce_mb.py --budget medium      # the issue-10 sweep: 30 runs of <= 15 min
    python benchmarks/reproduce_mb.py --envs pendulum_m_l --seeds 0 --methods oracle none
    python benchmarks/reproduce_mb.py --budget medium --table-only   # the table from results/ alone
"""

from __future__ import annotations

from sweep import Metric, Sweep

MODEL_BASED = Sweep(
    algo="mb",
    budget="medium",
    methods=("oracle", "domino", "mino", "tmcl", "none"),
    envs=("pendulum_m_l", "halfcheetah_m_d"),
    seeds=(0, 1, 2),
    metrics=(
        Metric("test", "return", "test return"),
        Metric("test", "one_step_mse", "test 1-step MSE"),
        Metric("test", "multi_step_mse", "test 5-step MSE"),
        Metric("train", "return", "train return"),
    ),
)

if __name__ == "__main__":
    MODEL_BASED.main(__doc__.splitlines()[0])
