"""Resident memory of a long traced run, through the runner as the command line runs it.

Experiment 1's clients in its hallway, the run not ended by reaching the far room
(collision avoidance turns the robot round there), for N robot-seconds in virtual
time, in two ways: ``streamed``, the trace written to a file as the run goes (what
``python -m examples.experiment1`` does), and ``kept``, every record held for the
end (``run`` without a trace path, how every run kept its trace before).  Resident
memory is sampled after a garbage collection every N/20 robot-seconds; the growth
is the least-squares slope after the first tenth, in bytes per robot-second.
Each way runs in a process of its own (memory freed by one would hide the
other's growth).  Prints one JSON line.

    python -m benchmarks.trace_memory [robot-seconds]   # default 10,000 (kept: a fifth)
"""

from __future__ import annotations

import asyncio
import dataclasses
import gc
import json
import logging
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import emit, resident_bytes
from commanding_sensors import clock
from commanding_sensors.tooling.runner import run
from examples.experiment1 import EXPERIMENT

ENDLESS = dataclasses.replace(EXPERIMENT, finished=None)


async def measure(seconds: float, trace: Path | None) -> dict[str, float]:
    samples: list[tuple[float, int]] = []
    loop = asyncio.get_running_loop()
    start = loop.time()

    async def sample() -> None:
        while True:
            gc.collect()
            samples.append((loop.time() - start, resident_bytes()))
            await asyncio.sleep(seconds / 20)

    sampler = asyncio.create_task(sample())
    try:
        result = await run(ENDLESS, seed=1, duration=seconds, trace=trace)
    finally:
        sampler.cancel()
    t, rss = np.array(samples, dtype=np.float64).T
    after = t >= seconds / 10
    slope = float(np.polyfit(t[after], rss[after], 1)[0])
    return {
        "robot_seconds": seconds,
        "records_in_memory": len(result.trace.records),
        "rss_mb_at_end": float(rss[-1]) / 2**20,
        "growth_bytes_per_robot_s": slope,
    }


def one(way: str, seconds: float) -> dict[str, float]:
    """One way, in this process."""
    logging.disable(logging.WARNING)
    if way == "kept":
        return clock.run(measure(seconds, None))
    with tempfile.TemporaryDirectory() as folder:
        trace = Path(folder) / "long.jsonl"
        figures = clock.run(measure(seconds, trace))
        figures["trace_mb"] = trace.stat().st_size / 2**20
    return figures


def main(seconds: float = 10_000.0) -> None:
    started = time.perf_counter()
    ways = {}
    for way, length in (("streamed", seconds), ("kept", seconds / 5)):
        done = subprocess.run(
            [sys.executable, "-m", "benchmarks.trace_memory", "--one", way, str(length)],
            capture_output=True,
            text=True,
            check=True,
        )
        ways[way] = json.loads(done.stdout)
    emit(
        {
            "benchmark": "resident memory of a long traced run of experiment 1's clients "
            "(runner.run, virtual time)",
            **ways,
            "wall_s": time.perf_counter() - started,
        }
    )


if __name__ == "__main__":
    if sys.argv[1:2] == ["--one"]:
        print(json.dumps(one(sys.argv[2], float(sys.argv[3]))))
    else:
        main(*(float(arg) for arg in sys.argv[1:2]))
