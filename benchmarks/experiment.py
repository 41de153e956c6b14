"""Experiment 1 of the paper in virtual time: wall-clock milliseconds per
robot-second, the whole library included (server, sensing, clients, simulator),
and what writing its trace adds, the same run with the trace off and on.

No figure.  Each run ends when the robot is through the hallway (or at the
experiment's duration); then its trace is written as MCAP (the Foxglove SDK's
writer) and as JSON lines, each timed alone and sized.  What writing adds is its
share of the experiment's wall time with the trace off (``run_sync`` from call to
return); ``wall_ms_per_robot_second`` is the run's own time, as before.  Each of
three seeds runs five times; each time reported is, per seed, the best of the
five (the machine's load only ever adds), summed over the seeds.  Single thread.
Prints one JSON line.

    python -m benchmarks.experiment
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from commanding_sensors.tooling.mcap_trace import write_mcap_trace
from commanding_sensors.tooling.runner import run_sync
from commanding_sensors.tooling.trace import write_trace
from examples.experiment1 import EXPERIMENT


def one_run(seed: int, folder: Path) -> dict[str, float]:
    """The wall seconds of one run and of writing its trace both ways, its robot
    seconds, the bytes written, and whether it failed."""
    started = time.perf_counter()
    result = run_sync(EXPERIMENT, seed=seed)
    measured = {
        "experiment": time.perf_counter() - started,
        "wall": result.wall_seconds,
        "robot": result.sim_seconds,
        "failures": float(not result.success),
    }
    trace = result.trace
    for kind, write in (("mcap", write_mcap_trace), ("jsonl", write_trace)):
        started = time.perf_counter()
        path = write(folder / f"run.{kind}", trace.header, trace.records, end=trace.end)
        measured[kind] = time.perf_counter() - started
        measured[f"{kind}_bytes"] = path.stat().st_size
    return measured


def main(seeds: tuple[int, ...] = (1, 2, 3), repeats: int = 5) -> None:
    with tempfile.TemporaryDirectory() as folder:
        runs = {seed: [one_run(seed, Path(folder)) for _ in range(repeats)] for seed in seeds}
    best = {
        key: sum(min(run[key] for run in runs[seed]) for seed in seeds)
        for key in runs[seeds[0]][0]
    }
    wall, robot_seconds, experiment = best["wall"], best["robot"], best["experiment"]
    print(
        json.dumps(
            {
                "benchmark": "experiment 1 in virtual time, no figure; trace off, then on",
                "seeds": len(seeds),
                "robot_seconds": round(robot_seconds, 1),
                "wall_seconds": round(wall, 2),
                "wall_ms_per_robot_second": round(1000 * wall / robot_seconds, 2),
                "failed_runs": int(best["failures"]),
                "experiment_seconds": round(experiment, 2),
                "mcap_write_seconds": round(best["mcap"], 3),
                "mcap_adds_percent": round(100 * best["mcap"] / experiment, 1),
                "mcap_bytes": int(best["mcap_bytes"]),
                "jsonl_write_seconds": round(best["jsonl"], 3),
                "jsonl_adds_percent": round(100 * best["jsonl"] / experiment, 1),
                "jsonl_bytes": int(best["jsonl_bytes"]),
                "mcap_size_of_jsonl": round(best["mcap_bytes"] / best["jsonl_bytes"], 2),
            }
        )
    )


if __name__ == "__main__":
    main()
