"""Model-free reproduction (Table 1): PPO+DOMINO vs PPO+MINO vs plain PPO, at the ``paper`` budget.

Runs ``python -m torchrl_domino.train recipe=ppo_<method> env=<env> budget=paper seed=<seed>`` for every
combination, each in ``benchmarks/runs/ppo_paper/<env>/<method>/seed<seed>``, and resumes a stopped
sweep (see ``sweep.py``). The ``ppo_domino`` and ``ppo_mino`` recipes pre-train their encoder on random
episodes first. Then it prints the mean ± std (over seeds) of the last evaluation's train and test
return, and of their mean over the last 5 evaluations (the last 50k steps at the paper budget), with the
wall-clock time per run, as a markdown table (also written to ``<out>/table.md``).

    python benchmarks/reproduce_ppo.py --jobs 2             # the full sweep (about 25 min a run)
    python benchmarks/reproduce_ppo.py --methods domino tmcl --seeds 0
    python benchmarks/reproduce_ppo.py --budget cpu         # 100k steps instead of 0.5M
    python benchmarks/reproduce_ppo.py --table-only         # aggregate what has finished
"""

from __future__ import annotations

from sweep import Metric, Sweep

MODEL_FREE = Sweep(
    algo="ppo",
    budget="paper",
    methods=("domino", "mino", "none"),
    envs=("cartpole_swingup_f_l", "pendulum_m_l"),
    seeds=(0, 1, 2),
    metrics=(
        Metric("train", "return", "train return"),
        Metric("test", "return", "test return"),
        Metric("train", "return", "train, last 5 evals", last=5),
        Metric("test", "return", "test, last 5 evals", last=5),
    ),
)

if __name__ == "__main__":
    MODEL_FREE.main(__doc__.splitlines()[0])
