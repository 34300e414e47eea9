# @package _global_
# Between cpu and paper: at most 15 min a run on 2 CPU cores, enough for the no-context -> oracle gap to
# show in test return. What it sets depends on the algo: see algo_budget/<algo>_medium.yaml.
# The values are merged into algo, planner, env and pretrain: `--cfg job` shows them there.
budget: medium
