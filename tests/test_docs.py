"""Every ```python block of README.md and docs/*.md runs as written, each as its own script.

A block that is deliberately a fragment carries ``<!-- fragment -->`` on the line before it (rare).
docs/compose.md's script is run, with checks on what it prints, by test_compose_example.py.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FRAGMENT = "<!-- fragment -->"
BLOCK = re.compile(r"^```python\n(.*?)^```$", re.M | re.S)
CHECKED_ELSEWHERE = {"docs/compose.md"}


def python_blocks() -> list[tuple[str, int, str]]:
    """``(file, line, source)`` of every python block that should run."""
    blocks = []
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        name = str(path.relative_to(ROOT))
        text = path.read_text()
        for match in BLOCK.finditer(text):
            before = text[: match.start()].rstrip("\n").rsplit("\n", 1)[-1]
            if before.strip() != FRAGMENT and name not in CHECKED_ELSEWHERE:
                blocks.append((name, text[: match.start()].count("\n") + 1, match.group(1)))
    return blocks


BLOCKS = python_blocks()


def test_the_docs_have_python_blocks_to_run():
    files = {name for name, _, _ in BLOCKS}
    assert {"README.md", "docs/components.md", "docs/transforms.md", "docs/envs.md"} <= files


@pytest.mark.parametrize(("name", "line", "source"), BLOCKS, ids=[f"{n}:{line}" for n, line, _ in BLOCKS])
def test_a_python_block_runs_as_written(name, line, source, tmp_path):
    script = tmp_path / "block.py"
    script.write_text(source)
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path
    )
    assert done.returncode == 0, f"{name}, the block at line {line}:\n{done.stderr[-3000:]}"
