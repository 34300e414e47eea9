"""What the timing scripts in ``benchmarks/`` measure against, as library code: the same step written in
plain PyTorch (:mod:`~torchrl_domino.benchmarking.train_step`,
:mod:`~torchrl_domino.benchmarking.pearl_step`), a hand-written gymnasium loop
(:mod:`~torchrl_domino.benchmarking.ppo_throughput`), the trainers they time and the checks that the two
agree. The scripts are their command lines and reports."""
