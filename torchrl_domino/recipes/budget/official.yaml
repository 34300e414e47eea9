# @package _global_
# What the official code behind the paper's figures runs (YaoMarkMu/DOMINO_MB-MetaRL), model-based only:
# see algo_budget/mb_official.yaml and docs/recipes.md ("budget=official"), value by value with sources.
# `paper` is the appendix's text.
budget: official
