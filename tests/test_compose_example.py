"""docs/compose.md: its script runs as written and prints one line of finite losses per iteration."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "compose.md"
NUMBER = r"(-?\d+\.\d+|nan|-?inf)"
LINE = re.compile(
    rf"^iteration (\d+)  reward {NUMBER}  loss_infonce {NUMBER}  loss_prediction {NUMBER}$", re.M
)


def test_compose_script_runs_and_reports_each_iteration(tmp_path):
    blocks = re.findall(r"^```python\n(.*?)^```$", DOC.read_text(), re.M | re.S)
    assert len(blocks) == 1, f"docs/compose.md should hold one python block, found {len(blocks)}"
    script = tmp_path / "compose_example.py"
    script.write_text(blocks[0])
    result = subprocess.run(
        [sys.executable, str(script)], timeout=900, capture_output=True, text=True, cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr
    lines = LINE.findall(result.stdout)
    assert [int(line[0]) for line in lines] == [0, 1, 2], result.stdout
    for _, reward, loss_infonce, loss_prediction in lines:
        values = [float(reward), float(loss_infonce), float(loss_prediction)]
        assert all(math.isfinite(v) for v in values), result.stdout
        assert -16.3 <= float(reward) <= 0.0, result.stdout  # Pendulum's reward range per step
