"""Experiment 3 of the paper: a door finder instead of the goal seeker.

Collision avoidance (priority 1), a door finder (a commanding sensor that finds an
open door in a side wall from the sonar readings and steers the robot through it,
priority 5) and the simple navigator (priority 9), in a hallway with two open
doors at different places.  The robot must find a door and pass through it into
the room behind, with no collision.

    python -m examples.experiment3 [--seed N] [--realtime] [--plot PATH] ...
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from commanding_sensors.clients import CollisionAvoidance, DoorFinder, Navigator
from commanding_sensors.description import RobotDescription
from commanding_sensors.frames import Reactor, Status, status_of
from commanding_sensors.robot import Pose
from commanding_sensors.sensors import ReactionConfig
from commanding_sensors.sim import World
from commanding_sensors.tooling.runner import Experiment, RunResult, main

WORLD = Path(__file__).parent / "worlds" / "two_doors.toml"
WIDTH = 2.4  # m: the hallway's width, between y = 0 and y = 2.4
INSIDE = 0.4  # m: how far past the hallway's wall counts as through the door


def clients(world: World, description: RobotDescription) -> list[Reactor]:
    return [
        CollisionAvoidance(
            sensors=ReactionConfig.for_corridor(WIDTH, description=description),
            description=description,
        ),
        DoorFinder(description=description),
        Navigator(),
    ]


def finished(pose: Pose, reactors: Sequence[Reactor]) -> bool:
    return any(status_of(r) is Status.SUCCEEDED for r in reactors)


def through_a_door(result: RunResult) -> bool:
    """The robot ended in a room behind a side wall, not in the hallway."""
    end = result.path[-1]
    return end.y < -INSIDE or end.y > WIDTH + INSIDE


def check(result: RunResult) -> list[str]:
    failures = []
    if result.collisions:
        failures.append(f"{result.collisions} collisions")
    if not through_a_door(result):
        end = result.path[-1]
        failures.append(f"still in the hallway at ({end.x:.2f}, {end.y:.2f})")
    return failures


EXPERIMENT = Experiment(
    name="experiment3",
    title="Collision avoidance + door finder + navigator, a hallway with two open doors",
    world=WORLD,
    clients=clients,
    duration=150.0,
    check=check,
    finished=finished,
)

if __name__ == "__main__":
    sys.exit(main(EXPERIMENT))
