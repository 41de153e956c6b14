"""The clients on the real simulator and server, in virtual time: the door finder
on the experiment-3 world and a plain wall, the goal seeker's pure decision, and
the supervisor switching clients."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from commanding_sensors import Pose, Server, SimulatedRobot, World, clock
from commanding_sensors.clients import (
    CollisionAvoidance,
    DoorFinder,
    DoorFinderConfig,
    Halt,
    Navigator,
    Phase,
    SeekerConfig,
    Supervisor,
    goal_in_odometry,
    steer,
)
from commanding_sensors.frames import Reactor
from commanding_sensors.sensing import SensorHub
from commanding_sensors.sensors import ReactionConfig

WORLDS = Path(__file__).parent.parent / "examples" / "worlds"


async def drive(
    world: World,
    seed: int,
    clients: list[Reactor],
    done: Callable[[SimulatedRobot], bool],
    limit: float,
    sample: Callable[[Pose], None] | None = None,
) -> tuple[SimulatedRobot, Server, list[int]]:
    robot = SimulatedRobot(world, seed=seed)
    async with Server(robot) as server, SensorHub(server) as hub:
        ids = [hub.attach(c).client.id for c in clients]
        t = 0.0
        while t < limit and not done(robot):
            await asyncio.sleep(0.25)
            t += 0.25
            if sample is not None:
                sample(robot.true_pose)
        return robot, server, ids


def collisions(robot: SimulatedRobot) -> int:
    return len(robot.telemetry.of_kind("collision"))


# -- door finder -------------------------------------------------------------------


def find_doors(world: World, seed: int) -> list[Any]:
    finder = DoorFinder(DoorFinderConfig(steer=False))
    clients: list[Reactor] = [
        CollisionAvoidance(sensors=ReactionConfig.for_corridor(2.4)),
        finder,
        Navigator(),
    ]
    robot, _, _ = clock.run(drive(world, seed, clients, lambda r: r.true_pose.x > 24, 100))
    assert collisions(robot) == 0
    return finder.doors


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_door_finder_finds_both_doors_despite_noise(seed: int) -> None:
    world = World.from_toml(WORLDS / "two_doors.toml")
    start = world.start.x  # odometry x is world x minus this
    doors = find_doors(world, seed)
    assert [(d.side, round(d.centre + start)) for d in doors] == [("right", 7), ("left", 17)]
    for door in doors:
        assert abs(door.centre + start - (7 if door.side == "right" else 17)) < 0.2
        assert 0.7 < door.width < 1.3


def test_door_finder_keeps_a_bounded_memory_and_still_finds_the_doors() -> None:
    """Open evidence more than 2 m behind is forgotten and one door is kept: the
    same doors are found (the last one kept), and more than 2 m past the last door
    nothing is remembered any more."""
    world = World.from_toml(WORLDS / "two_doors.toml")
    finder = DoorFinder(DoorFinderConfig(steer=False, memory=2.0, keep_doors=1))
    clients: list[Reactor] = [
        CollisionAvoidance(sensors=ReactionConfig.for_corridor(2.4)),
        finder,
        Navigator(),
    ]
    cells: list[int] = []

    def sample(pose: Pose) -> None:
        cells.append(finder.detector.cells)

    clock.run(drive(world, 1, clients, lambda r: r.true_pose.x > 24, 100, sample))
    assert [(d.side, round(d.centre + world.start.x)) for d in finder.doors] == [("left", 17)]
    assert max(cells) > 0 and cells[-1] == 0


def test_door_finder_reports_no_door_along_a_plain_wall() -> None:
    world = World.from_toml(WORLDS / "two_doors.toml")
    data = world.spec.model_dump()
    for door in data["doors"]:
        door["open"] = False
    assert find_doors(World.from_dict(data), seed=4) == []


# The three experiments end to end: tests/test_experiments.py, through the examples.


# -- goal seeker, supervisor -------------------------------------------------------


def test_steer_is_a_pure_decision() -> None:
    cfg = SeekerConfig()
    assert steer(Pose(0, 0, 0), (5, 0), cfg) is None
    assert steer(Pose(0, 0, 0), (0.08, 0.05), cfg) == ("STOP", 0.0)  # within 0.12 m
    # Held on its heading it would pass 0.5 m wide of a goal 5 m ahead: it turns.
    name, angle = steer(Pose(0, 0, 0), (5, 0.5), cfg) or ("", 0.0)
    assert name == "TURN-LEFT" and angle == pytest.approx(math.degrees(math.atan2(0.5, 5)))
    assert steer(Pose(0, 0, 0), (5, 0.1), cfg) is None  # 1.1 degrees: let be
    assert steer(Pose(0, 0, 0), (0, 5), cfg) == ("TURN-LEFT", 45.0)
    name, angle = steer(Pose(0, 0, 0), (5, -2), cfg) or ("", 0.0)
    assert name == "TURN-RIGHT" and angle == pytest.approx(math.degrees(math.atan2(2, 5)))
    assert goal_in_odometry(Pose(2, 4, math.pi / 2), (2, 6)) == pytest.approx((2, 0))


def test_supervisor_switches_clients_and_priorities() -> None:
    async def body() -> tuple[list[tuple[float, str]], list[str], list[Any], float]:
        world = World.from_toml(WORLDS / "two_doors.toml")
        robot = SimulatedRobot(world, seed=1)
        async with Server(robot) as server, SensorHub(server) as hub:
            registry: dict[str, Reactor] = {
                "ca": CollisionAvoidance(sensors=ReactionConfig.for_corridor(2.4)),
                "nav": Navigator(),
                "halt": Halt(),
            }
            phases = [
                Phase("cruise", {"ca": 1, "nav": 9}, until=lambda f: f.time > 6),
                Phase("demote", {"ca": 1, "nav": 8}, until=lambda f: f.time > 10),
                Phase("halt", {"ca": 1, "halt": 2}),
            ]
            supervisor = Supervisor(hub, registry, phases)
            hub.attach(supervisor)
            await asyncio.sleep(3)
            names = sorted(c.name for c in server.clients)
            await asyncio.sleep(12)
            priorities = [(c.name, c.priority) for c in server.clients]
            return supervisor.history, names, priorities, robot.true_pose.x

    history, names, priorities, x_end = clock.run(body())
    assert [name for _, name in history] == ["cruise", "demote", "halt"]
    assert names == ["Supervisor", "ca", "nav"]
    assert sorted(priorities) == [("Supervisor", 10), ("ca", 1), ("halt", 2)]
    assert 2.0 < x_end < 6.0  # it drove, then the halt client stopped it


def test_supervisor_refuses_an_unknown_client() -> None:
    async def body() -> None:
        robot = SimulatedRobot(World.from_toml(WORLDS / "two_doors.toml"))
        async with Server(robot) as server, SensorHub(server) as hub:
            with pytest.raises(ValueError, match=r"phase 'p': no client named \['navigator'\]"):
                Supervisor(hub, {"nav": Navigator()}, [Phase("p", {"navigator": 9})])
            assert [c.name for c in server.clients] == []

    clock.run(body())


def test_collision_avoidance_keeps_to_the_middle_of_a_narrow_passage() -> None:
    """Table 1 has no command when both sides are close; collision avoidance still
    brings a robot that started 0.15 m off-centre in a 1.4 m passage back to the
    middle (turning away from the nearer wall), with no collision.  (Much further
    off, its oblique front and rear sonars read close too: all four close is
    Table 1's STOP, the deadlock that needs outside help.)"""
    world = World.from_dict(
        {
            "start": {"x": 1.0, "y": 0.85},
            "walls": [{"points": [[0, 0], [40, 0]]}, {"points": [[0, 1.4], [40, 1.4]]}],
        }
    )
    clients: list[Reactor] = [
        CollisionAvoidance(sensors=ReactionConfig.for_corridor(2.4)),
        Navigator(),
    ]
    ys: list[float] = []
    robot, _, _ = clock.run(
        drive(world, 3, clients, lambda r: r.true_pose.x > 20, 90, lambda p: ys.append(p.y))
    )
    assert collisions(robot) == 0 and robot.true_pose.x > 20
    assert abs(ys[0] - 0.85) < 0.01
    assert max(abs(y - 0.7) for y in ys[-20:]) < 0.12  # the last 5 s: near the middle
