"""Reporting: run summaries (``results.json``) read into grid cells, and the tables, claimed-pair
comparisons and paper figures built from them (``python -m torchrl_domino.reporting.report``).

Reads summaries only: nothing here imports a trainer, and nothing in ``training/`` imports this.
"""
