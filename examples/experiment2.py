"""Experiment 2 of the paper: a goal-directed client added between the two.

Collision avoidance (priority 1), a goal seeker that keeps turning the robot
towards a goal from its odometry (priority 5) and the simple navigator (priority 9),
in a room where a wall stands between the start and the goal.  The robot must reach
within 0.3 m of the goal with no collision; near the wall collision avoidance takes
over, and the goal seeker turns the robot back towards the goal afterwards.

    python -m examples.experiment2 [--seed N] [--realtime] [--plot PATH] ...
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from pathlib import Path

from commanding_sensors.clients import (
    CollisionAvoidance,
    GoalSeeker,
    Navigator,
    SeekerConfig,
    goal_in_odometry,
)
from commanding_sensors.description import RobotDescription
from commanding_sensors.frames import Reactor, Status, status_of
from commanding_sensors.robot import Pose
from commanding_sensors.sim import World
from commanding_sensors.tooling.runner import Experiment, RunResult, main

WORLD = Path(__file__).parent / "worlds" / "wall_between.toml"
REACH = 0.3  # m: how close to the goal counts as reaching it


def clients(world: World, description: RobotDescription) -> list[Reactor]:
    if world.goal is None:
        raise ValueError(f"{world.source}: experiment 2 needs a [goal] in its world")
    goal = goal_in_odometry(world.start, (world.goal.x, world.goal.y))
    seeker = GoalSeeker(goal, SeekerConfig.for_description(description))
    return [CollisionAvoidance(description=description), seeker, Navigator()]


def finished(pose: Pose, reactors: Sequence[Reactor]) -> bool:
    return any(status_of(r) is Status.SUCCEEDED for r in reactors)


def goal_distance(result: RunResult) -> float:
    goal = result.world.goal
    assert goal is not None
    end = result.path[-1]
    return math.hypot(end.x - goal.x, end.y - goal.y)


def avoidance_turned(result: RunResult) -> bool:
    """Collision avoidance won a decision with a turn at least once."""
    return any(
        d.winner is not None
        and d.winner.client_id == 1
        and d.winner.command.name.startswith("TURN")
        for d in result.trace.decisions
    )


def check(result: RunResult) -> list[str]:
    failures = []
    if result.collisions:
        failures.append(f"{result.collisions} collisions")
    if (distance := goal_distance(result)) > REACH:
        failures.append(f"ended {distance:.2f} m from the goal (bound {REACH} m)")
    if not avoidance_turned(result):
        failures.append("collision avoidance never took over near the wall")
    return failures


EXPERIMENT = Experiment(
    name="experiment2",
    title="Collision avoidance + goal seeker + navigator, a wall between start and goal",
    world=WORLD,
    clients=clients,
    duration=200.0,
    check=check,
    finished=finished,
)

if __name__ == "__main__":
    sys.exit(main(EXPERIMENT))
