"""Experiment 1 of the paper in virtual time: wall-clock milliseconds per
robot-second, the whole library included (server, sensing, clients, simulator).

No figure and no trace file.  Each run ends when the robot is through the hallway
(or at the experiment's duration).  Three seeds make a pass; the best of three
passes is reported (the machine's load only ever adds).  Single thread.  Prints
one JSON line.

    python -m benchmarks.experiment
"""

from __future__ import annotations

import json

from commanding_sensors.tooling.runner import run_sync
from examples.experiment1 import EXPERIMENT


def one_pass(seeds: tuple[int, ...]) -> tuple[float, float, int]:
    """Wall seconds, robot seconds and failed runs of one run per seed."""
    wall = robot_seconds = 0.0
    failures = 0
    for seed in seeds:
        result = run_sync(EXPERIMENT, seed=seed)
        wall += result.wall_seconds
        robot_seconds += result.sim_seconds
        failures += not result.success
    return wall, robot_seconds, failures


def main(seeds: tuple[int, ...] = (1, 2, 3), passes: int = 3) -> None:
    wall, robot_seconds, failures = min(one_pass(seeds) for _ in range(passes))
    print(
        json.dumps(
            {
                "benchmark": "experiment 1 in virtual time, no figure, no trace file",
                "seeds": len(seeds),
                "robot_seconds": round(robot_seconds, 1),
                "wall_seconds": round(wall, 2),
                "wall_ms_per_robot_second": round(1000 * wall / robot_seconds, 2),
                "failed_runs": failures,
            }
        )
    )


if __name__ == "__main__":
    main()
