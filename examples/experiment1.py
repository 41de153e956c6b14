"""Experiment 1 of the paper: collision avoidance + a simple navigator.

Two clients: collision avoidance (a commanding sensor over the four sonar logical
sensors, Table 1, priority 1) and a navigator that always commands GO-FRWD
(priority 9), in a hallway that narrows and has a doorway in a cross wall.  The
robot must travel the whole hallway with no collision, near the centre line, and
the log shows collision avoidance taking over (``Accepted TURN-... from 1`` with
``Rejected GO-FRWD from 2``).

    python -m examples.experiment1 [--seed N] [--realtime] [--plot PATH] ...
"""

from __future__ import annotations

import sys
from pathlib import Path

from commanding_sensors.clients import CollisionAvoidance, Navigator
from commanding_sensors.runner import Experiment, RunResult, main
from commanding_sensors.sim import SimulatedRobot, World

WORLD = Path(__file__).parent / "worlds" / "hallway.toml"
END_X = 27.5  # m: the far room of the hallway, past the doorway at x = 24
CENTRE_Y = 1.2  # m: the hallway's centre line, wide and narrow parts alike
CENTRE_BOUND = 0.4  # m: the largest allowed distance from the centre line


def centre_deviation(result: RunResult) -> float:
    """The largest distance of the path from the centre line."""
    return max((abs(p.y - CENTRE_Y) for p in result.path), default=0.0)


def check(result: RunResult) -> list[str]:
    failures = []
    if result.collisions:
        failures.append(f"{result.collisions} collisions")
    reached = max((p.x for p in result.path), default=0.0)
    if reached < END_X:
        failures.append(f"stopped at x = {reached:.2f} m, short of {END_X} m")
    if (deviation := centre_deviation(result)) > CENTRE_BOUND:
        failures.append(f"{deviation:.2f} m off the centre line (bound {CENTRE_BOUND} m)")
    if not result.took_over(client_id=1, loser_id=2):
        failures.append("collision avoidance never took over from the navigator")
    return failures


def finished(robot: SimulatedRobot, world: World) -> bool:
    return robot.true_pose.x >= END_X


EXPERIMENT = Experiment(
    name="experiment1",
    title="Collision avoidance + simple navigator in a hallway",
    world=WORLD,
    clients=lambda world: [CollisionAvoidance(), Navigator()],
    duration=180.0,
    check=check,
    finished=finished,
)

if __name__ == "__main__":
    sys.exit(main(EXPERIMENT))
