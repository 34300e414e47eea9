"""Model-based reproduction: DOMINO vs MINO vs T-MCL vs no context, under the oracle ceiling.

One Hydra multirun of ``recipe=mb_<method> env=<env> budget=<budget> seed=<seed>`` over the grid, in
``benchmarks/runs/mb_<budget>/<overrides>``, on the joblib launcher (``--launcher submitit_slurm`` or
``ray`` elsewhere); see ``reporting/sweep.py``. Each finished run's summary goes to the committed
``results/mb_<budget>/<env>/<method>/seed<seed>.json``, so a sweep also resumes on a fresh machine. Then
it prints ``python -m torchrl_domino.reporting.report results/mb_<budget>``: the mean ± std (over seeds)
of the last evaluation's test and train return and prediction errors, with the wall-clock time per run.

    python benchmarks/reproduce_mb.py --budget medium      # the issue-10 sweep: 30 runs of <= 15 min
    python benchmarks/reproduce_mb.py --envs pendulum_m_l --seeds 0 --methods oracle none
    python benchmarks/reproduce_mb.py --budget medium --table-only   # the table from results/ alone
"""

from __future__ import annotations

from torchrl_domino.reporting.sweep import Grid

MODEL_BASED = Grid(
    algo="mb",
    budget="medium",
    methods=("oracle", "domino", "mino", "tmcl", "none"),
    envs=("pendulum_m_l", "halfcheetah_m_d"),
    seeds=(0, 1, 2),
)

if __name__ == "__main__":
    MODEL_BASED.main(__doc__.splitlines()[0])
