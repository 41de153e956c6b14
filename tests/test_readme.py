"""The README's Python examples run as written (from the repository's root)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.DOTALL)
RUNNABLE = [block for block in BLOCKS if "asyncio.run(" in block or "clock.run(" in block]


def test_the_readme_has_runnable_examples() -> None:
    assert len(RUNNABLE) >= 2


@pytest.mark.parametrize("block", RUNNABLE, ids=lambda b: b.strip().splitlines()[0][:40])
def test_a_readme_example_runs(block: str) -> None:
    done = subprocess.run(
        [sys.executable, "-c", block], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    if "print(won.outcome" in block:
        assert done.stdout.strip() == "accepted rejected TURN-LEFT(angle=20)"
    if "FrontStop" in block:
        assert "Accepted STOP from 1" in done.stderr  # logging goes to stderr
