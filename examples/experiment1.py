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
from collections.abc import Sequence
from pathlib import Path

from commanding_sensors.clients import CollisionAvoidance, Navigator
from commanding_sensors.description import RobotDescription
from commanding_sensors.frames import Reactor
from commanding_sensors.robot import Pose
from commanding_sensors.sensors import ReactionConfig
from commanding_sensors.sim import World
from commanding_sensors.tooling.runner import Experiment, RunResult, main

WORLD = Path(__file__).parent / "worlds" / "hallway.toml"
END_X = 27.5  # m: the far room of the hallway, past the doorway at x = 24
CENTRE_Y = 1.2  # m: the hallway's centre line, wide and narrow parts alike
# Near the centre line: the mean distance from it over the run, and the largest
# (0.65 m leaves 0.25 m between the robot's side and a wall of the 2.4 m hallway).
CENTRE_MEAN_BOUND = 0.2  # m
CENTRE_MAX_BOUND = 0.65  # m
WIDTH = 2.4  # m: the hallway's width, which sets collision avoidance's side thresholds


def centre_deviation(result: RunResult) -> tuple[float, float]:
    """The mean and the largest distance of the path from the centre line."""
    distances = [abs(p.y - CENTRE_Y) for p in result.path] or [0.0]
    return sum(distances) / len(distances), max(distances)


def check(result: RunResult) -> list[str]:
    failures = []
    if result.collisions:
        failures.append(f"{result.collisions} collisions")
    reached = max((p.x for p in result.path), default=0.0)
    if reached < END_X:
        failures.append(f"got only to x = {reached:.2f} m, short of {END_X} m")
    mean, largest = centre_deviation(result)
    if not result.has_truth:
        result.notes.append("the centre line: the odometry drifts, and there is no truth")
    elif mean > CENTRE_MEAN_BOUND or largest > CENTRE_MAX_BOUND:
        failures.append(
            f"off the centre line by {mean:.2f} m on average, {largest:.2f} m at most "
            f"(bounds {CENTRE_MEAN_BOUND} m, {CENTRE_MAX_BOUND} m)"
        )
    if not result.took_over(client_id=1, loser_id=2):
        failures.append("collision avoidance never took over from the navigator")
    return failures


def clients(world: World, description: RobotDescription) -> list[Reactor]:
    sensors = ReactionConfig.for_corridor(WIDTH, description=description)
    return [CollisionAvoidance(sensors=sensors, description=description), Navigator()]


def finished(pose: Pose, reactors: Sequence[Reactor]) -> bool:
    return pose.x >= END_X + 0.3  # a little past it: poses are sampled at 10 Hz


EXPERIMENT = Experiment(
    name="experiment1",
    title="Collision avoidance + simple navigator in a hallway",
    world=WORLD,
    clients=clients,
    duration=180.0,
    check=check,
    finished=finished,
)

if __name__ == "__main__":
    sys.exit(main(EXPERIMENT))
