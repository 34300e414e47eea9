"""The recipes ship inside the wheel, so a plain `pip install .` finds them outside a checkout."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

from torchrl_domino.training.config.groups import GROUPS, RECIPES_DIR


def test_the_wheel_holds_every_recipe_file(tmp_path):
    root = Path(__file__).resolve().parent.parent
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
            str(root),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = tmp_path.glob("torchrl_domino-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {f"torchrl_domino/recipes/{p.relative_to(RECIPES_DIR)}" for p in RECIPES_DIR.rglob("*.yaml")}
    assert expected and expected <= names, sorted(expected - names)
    assert {path.split("/")[2] for path in expected if path.count("/") == 3} == set(GROUPS)
    assert "torchrl_domino/train.py" in names and "domino_envs/__init__.py" in names


def test_the_console_script_points_at_the_entry_point():
    from importlib.metadata import entry_points

    (script,) = [e for e in entry_points(group="console_scripts") if e.name == "domino-train"]
    assert script.value == "torchrl_domino.train:main"
