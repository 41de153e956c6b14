"""Same seed, same program: the same trace, byte for byte, in any process.

Each run is a fresh interpreter with its own ``PYTHONHASHSEED``, so anything that
depends on object identity or on string hashing (iterating a set of subscribers,
ordering by ``id()``) shows up as two different traces.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _trace(tmp_path: Path, name: str, seed: int, hash_seed: str) -> bytes:
    """The trace of ``python -m examples.NAME --seed SEED`` (20 robot seconds)."""
    path = tmp_path / f"{name}-{seed}-{hash_seed}.jsonl"
    command = [sys.executable, "-m", f"examples.{name}", "--seed", str(seed), "--quiet"]
    command += ["--duration", "20", "--trace", str(path), "--plot", str(path.with_suffix(".png"))]
    env = {**os.environ, "PYTHONHASHSEED": hash_seed}
    subprocess.run(command, cwd=ROOT, env=env, check=False, capture_output=True)
    return path.read_bytes()


@pytest.mark.parametrize(("name", "seed"), [("experiment1", 3), ("experiment3", 2)])
def test_the_same_seed_writes_the_same_trace_whatever_the_hash_seed(
    tmp_path: Path, name: str, seed: int
) -> None:
    first = _trace(tmp_path, name, seed, "0")
    second = _trace(tmp_path, name, seed, "12345")
    assert first.count(b"\n") > 100  # a real run: verdicts, readings, poses
    assert first == second


def test_another_seed_writes_another_trace(tmp_path: Path) -> None:
    assert _trace(tmp_path, "experiment1", 3, "0") != _trace(tmp_path, "experiment1", 4, "0")
