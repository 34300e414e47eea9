# @package _global_
# Seconds, for tests. What it sets depends on the algo: see algo_budget/<algo>_smoke.yaml.
# The values are merged into algo, planner, env and pretrain: `--cfg job` shows them there.
budget: smoke
