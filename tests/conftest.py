"""Every test runs in its own temporary directory, so nothing a test starts (a training run's default
``runs/<date>/...`` directory, wandb's files) can land in the checkout."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _run_in_a_temporary_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
