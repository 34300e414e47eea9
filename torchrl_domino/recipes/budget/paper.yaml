# @package _global_
# The paper's budget (App. D.1 and D.2). What it sets depends on the algo: see algo_budget/<algo>_paper.yaml.
# The values are merged into algo, planner, env and pretrain: `--cfg job` shows them there.
budget: paper
