"""Experiments 1 and 2 on a simulated Create 2 behind the Open Interface, in real
time, seed 1: the emulator's command line (``python -m commanding_sensors.emulator
--model create2 --experiment NAME``) in its own process, on a new pty, and the
runner's ``--robot create2:PORT`` driving it (the examples' clients, built for the
``create2`` description).  About 90 and 70 seconds of wall time."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager

from commanding_sensors.tooling.runner import run_sync
from examples.experiment1 import EXPERIMENT as EXPERIMENT1
from examples.experiment2 import EXPERIMENT as EXPERIMENT2


@contextmanager
def emulator(experiment: str) -> Iterator[str]:
    """The emulator's command line serving ``experiment``'s world; its pty's path."""
    process = subprocess.Popen(
        [sys.executable, "-m", "commanding_sensors.emulator", "--model", "create2",
         "--experiment", experiment],
        stdout=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        assert process.stdout is not None
        path = process.stdout.readline().strip()
        assert path.startswith("/dev/"), path
        yield path
    finally:
        process.terminate()
        process.wait(timeout=30)


def test_experiment1_over_the_create2_emulator() -> None:
    with emulator("experiment1") as path:
        result = run_sync(EXPERIMENT1, seed=1, robot=f"create2:{path}")
    assert result.success, result.failures
    assert result.trace.end is not None and result.trace.end.reason == "finished"
    assert not result.has_truth  # odometry only: the encoders, over the OI


def test_experiment2_over_the_create2_emulator() -> None:
    """The goal reached with no bumper contact.  In real time the runs differ from
    one another (the OI's latency and the machine's load move the robot's path),
    and some pass a wall's end closer than any seed in virtual time; collision
    avoidance keeps what the light bumpers saw, so an end between their beams
    still blocks the way ahead (see docs/create2.md)."""
    with emulator("experiment2") as path:
        result = run_sync(EXPERIMENT2, seed=1, robot=f"create2:{path}")
    assert result.trace.end is not None and result.trace.end.reason == "finished"
    assert result.collisions == 0
    assert result.success, result.failures
