"""Model-free reproduction (Table 1): PPO on the oracle, DOMINO, MINO and T-MCL contexts and plain PPO.

One Hydra multirun of ``recipe=ppo_<method> env=<env> budget=paper seed=<seed>`` over the grid, in
``benchmarks/runs/ppo_paper/<overrides>`` (see ``reporting/sweep.py``); it resumes a stopped sweep. The
``ppo_domino``, ``ppo_mino`` and ``ppo_tmcl`` recipes pre-train their encoder on random episodes first;
``ppo_oracle`` reads the true confounders, the ceiling, and plain PPO (``none``) is the floor. Then it
prints ``python -m torchrl_domino.reporting.report results/ppo_paper``: the mean ± std (over seeds) of the
last evaluation's train and test return, and of their mean over the last 5 evaluations (the last 50k steps
at the paper budget), the wall-clock time per run, and the paper's own figure (Tables 1-2). The paper
runs 5 seeds.

    python benchmarks/reproduce_ppo.py --jobs 2             # the full sweep (about 25 min a run)
    python benchmarks/reproduce_ppo.py --seeds 0 1 2 --jobs 2   # every method's first 3 seeds first
    python benchmarks/reproduce_ppo.py --methods domino tmcl --seeds 0
    python benchmarks/reproduce_ppo.py --budget cpu         # 100k steps instead of 0.5M
    python benchmarks/reproduce_ppo.py --table-only         # aggregate what has finished
"""

from __future__ import annotations

from torchrl_domino.reporting.sweep import Grid

MODEL_FREE = Grid(
    algo="ppo",
    budget="paper",
    methods=("oracle", "domino", "mino", "tmcl", "none"),
    envs=("cartpole_swingup_f_l", "pendulum_m_l"),
    seeds=(0, 1, 2, 3, 4),
)

if __name__ == "__main__":
    MODEL_FREE.main(__doc__.splitlines()[0])
