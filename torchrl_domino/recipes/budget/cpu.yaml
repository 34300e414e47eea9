# @package _global_
# A reduced budget for 2 CPU cores (minutes). What it sets depends on the algo: see algo_budget/<algo>_cpu.yaml.
# The values are merged into algo, planner, env and pretrain: `--cfg job` shows them there.
budget: cpu
