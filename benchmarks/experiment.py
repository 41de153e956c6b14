"""Experiment 1 of the paper in virtual time: wall-clock milliseconds per
robot-second, the whole library included (server, sensing, clients, simulator),
and what writing its trace adds, the same run with the trace off and on.

No figure.  Each run ends when the robot is through the hallway (or at the
experiment's duration); then its trace is written as MCAP (the Foxglove SDK's
writer) and as JSON lines, each timed alone and sized.  Three seeds make a pass;
the best of three passes is reported for each time (the machine's load only ever
adds).  Single thread.  Prints one JSON line.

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


def one_pass(seeds: tuple[int, ...], folder: Path) -> dict[str, float]:
    """Wall seconds of the runs and of writing their traces, robot seconds, bytes
    written and failed runs, summed over one run per seed."""
    totals = dict.fromkeys(
        ("wall", "robot", "failures", "mcap", "jsonl", "mcap_bytes", "jsonl_bytes"), 0.0
    )
    for seed in seeds:
        result = run_sync(EXPERIMENT, seed=seed)
        totals["wall"] += result.wall_seconds
        totals["robot"] += result.sim_seconds
        totals["failures"] += not result.success
        trace = result.trace
        for kind, write in (("mcap", write_mcap_trace), ("jsonl", write_trace)):
            started = time.perf_counter()
            path = write(folder / f"run.{kind}", trace.header, trace.records, end=trace.end)
            totals[kind] += time.perf_counter() - started
            totals[f"{kind}_bytes"] += path.stat().st_size
    return totals


def main(seeds: tuple[int, ...] = (1, 2, 3), passes: int = 3) -> None:
    with tempfile.TemporaryDirectory() as folder:
        runs = [one_pass(seeds, Path(folder)) for _ in range(passes)]
    best = {key: min(run[key] for run in runs) for key in runs[0]}
    wall, robot_seconds = best["wall"], best["robot"]
    print(
        json.dumps(
            {
                "benchmark": "experiment 1 in virtual time, no figure; trace off, then on",
                "seeds": len(seeds),
                "robot_seconds": round(robot_seconds, 1),
                "wall_seconds": round(wall, 2),
                "wall_ms_per_robot_second": round(1000 * wall / robot_seconds, 2),
                "failed_runs": int(best["failures"]),
                "mcap_write_seconds": round(best["mcap"], 3),
                "mcap_adds_percent": round(100 * best["mcap"] / wall, 1),
                "mcap_bytes": int(best["mcap_bytes"]),
                "jsonl_write_seconds": round(best["jsonl"], 3),
                "jsonl_adds_percent": round(100 * best["jsonl"] / wall, 1),
                "jsonl_bytes": int(best["jsonl_bytes"]),
                "mcap_size_of_jsonl": round(best["mcap_bytes"] / best["jsonl_bytes"], 2),
            }
        )
    )


if __name__ == "__main__":
    main()
