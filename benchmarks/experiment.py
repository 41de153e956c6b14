"""Experiment 1 of the paper in virtual time: wall-clock milliseconds per
robot-second, the whole library included (server, sensing, clients, simulator),
and what writing its trace as the run goes adds: the same run with the trace off,
then written as JSON lines, then as MCAP (the Foxglove SDK's writer).

No figure.  Each run ends when the robot is through the hallway (or at the
experiment's duration).  A run with its trace off keeps every record in memory; a
run that writes its trace streams it to the file (``run(trace=PATH)``) and keeps
only what its judgement needs, so what writing adds is the whole run's wall time
(``run_sync`` from call to return, the file closed) against the run's with the
trace off.  Each of three seeds runs five times each way, the ways interleaved;
each time reported is, per seed, the best of the five (the machine's load only
ever adds), summed over the seeds.  Single thread.  Prints one JSON line.

Beside the wall times, the same comparison in the process's CPU time
(``*_cpu_adds_percent``: on a machine shared with other work, the wall time of a
run stretches with everyone else's load, its CPU time much less) and the load
average before and after (``load``).

    python -m benchmarks.experiment
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from benchmarks.common import emit
from commanding_sensors.tooling.runner import run_sync
from examples.experiment1 import EXPERIMENT

WAYS = ("off", "jsonl", "mcap")


def one_run(seed: int, way: str, folder: Path) -> dict[str, float]:
    """The wall seconds of one whole run (its trace written ``way``), the run's
    own wall and robot seconds, the bytes written, and whether it failed."""
    trace = None if way == "off" else folder / f"run.{way}"
    started, cpu = time.perf_counter(), time.process_time()
    result = run_sync(EXPERIMENT, seed=seed, trace=trace)
    return {
        "whole": time.perf_counter() - started,
        "cpu": time.process_time() - cpu,
        "wall": result.wall_seconds,
        "robot": result.sim_seconds,
        "failures": float(not result.success),
        "bytes": float(trace.stat().st_size) if trace is not None else 0.0,
    }


def main(seeds: tuple[int, ...] = (1, 2, 3), repeats: int = 5) -> None:
    runs: dict[tuple[int, str], list[dict[str, float]]] = {}
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(repeats):
            for seed in seeds:
                for way in WAYS:
                    runs.setdefault((seed, way), []).append(one_run(seed, way, Path(folder)))

    def best(way: str, key: str) -> float:
        return sum(min(run[key] for run in runs[seed, way]) for seed in seeds)

    off, off_cpu = best("off", "whole"), best("off", "cpu")
    report: dict[str, object] = {
        "benchmark": "experiment 1 in virtual time, no figure; trace off, JSON lines, MCAP",
        "seeds": len(seeds),
        "robot_seconds": best("off", "robot"),
        "wall_seconds": best("off", "wall"),
        "wall_ms_per_robot_second": 1000 * best("off", "wall") / best("off", "robot"),
        "failed_runs": int(best("off", "failures")),
        "trace_off_seconds": off,
        "trace_off_cpu_seconds": off_cpu,
        "load": [round(load_before, 2), round(os.getloadavg()[0], 2)],
    }
    for way in ("jsonl", "mcap"):
        report[f"{way}_seconds"] = best(way, "whole")
        report[f"{way}_adds_percent"] = 100 * (best(way, "whole") - off) / off
        report[f"{way}_cpu_adds_percent"] = 100 * (best(way, "cpu") - off_cpu) / off_cpu
        report[f"{way}_bytes"] = int(best(way, "bytes"))
    report["mcap_size_of_jsonl"] = best("mcap", "bytes") / best("jsonl", "bytes")
    emit(report)


if __name__ == "__main__":
    main()
