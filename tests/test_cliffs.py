"""Cliffs reach the clients (issue 12): the sensing task puts the cliff sensors'
readings in each frame of a robot that has them (the simulated Create 2, the
Create 2 driver) and none in a LABMATE's; collision avoidance reads a cliff as an
obstacle in that sensor's quarter, so the simulated Create 2 driven at a flight of
stairs by the navigator stays on the landing.

The simulator's tests run in virtual time (``clock.run``); the driver's over the
OI emulator on a real pty, in real time, waiting for conditions only.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable

import pytest

from commanding_sensors import Server, clock
from commanding_sensors.clients import CollisionAvoidance, Navigator
from commanding_sensors.clients.collision_avoidance import (
    CLIFF_DISTANCE,
    CliffSectors,
    cliff_response,
    cliffs_as_obstacles,
)
from commanding_sensors.commands import CommandName
from commanding_sensors.create2.driver import Create2Robot
from commanding_sensors.create2.emulator import serve_create2
from commanding_sensors.create2.oi import Hazards
from commanding_sensors.description import load_description
from commanding_sensors.frames import Frame
from commanding_sensors.robot import CliffState, cliff_reader
from commanding_sensors.sensing import SensorHub
from commanding_sensors.sensors import Distance, Distances
from commanding_sensors.sim import SimulatedRobot, World
from commanding_sensors.sim.sensors import wheels_dropped
from commanding_sensors.testing import RecordingRobot

CREATE2 = load_description("create2")

LANDING = {
    "name": "landing",
    "start": {"x": 1.0, "y": 1.5},
    "rooms": [{"min": [0.0, 0.0], "max": [6.0, 3.0]}],
    "cliffs": [{"min": [3.0, 0.0], "max": [4.0, 3.0], "label": "stairs down"}],
}
"""A landing 3 m wide with the stairs down across it, 2 m ahead of the start."""


# -- the mapping: a cliff is an obstacle in its sensor's quarter -----------------------


def far(range_: float = math.inf) -> Distance:
    return Distance("f", 1.0, range_, 0.0)


CLEAR = Distances(far(0.5), far(0.6), far(), far())


def test_the_create2s_cliff_sensors_look_into_three_quarters() -> None:
    # left (65 degrees), front left (20), front right (-20), right (-65)
    sectors = CliffSectors.of(CREATE2)
    assert sectors == CliffSectors(
        left=frozenset({0}),
        right=frozenset({3}),
        frwd=frozenset({1, 2}),
        bkwd=frozenset(),
        rightward=frozenset({2, 3}),
    )
    assert CliffSectors.of(load_description("labmate")) == CliffSectors()  # none


def test_a_cliff_reads_as_an_obstacle_in_its_sensors_direction() -> None:
    sectors = CliffSectors.of(CREATE2)
    assert cliffs_as_obstacles(CLEAR, (False,) * 4, sectors) is CLEAR
    ahead = cliffs_as_obstacles(CLEAR, (False, True, False, False), sectors)
    assert ahead.labels == ("f", "f", "c", "f")
    assert ahead.frwd == CLIFF_DISTANCE and ahead.frwd.range == 0.0  # the closest possible
    assert ahead.left == CLEAR.left and ahead.right == CLEAR.right  # the rest as read
    left = cliffs_as_obstacles(CLEAR, (True, False, False, False), sectors)
    assert left.labels == ("c", "f", "f", "f")
    corner = cliffs_as_obstacles(CLEAR, (False, False, True, True), sectors)
    assert corner.labels == ("f", "c", "c", "f")
    # a robot without cliff sensors there: nothing changes
    assert cliffs_as_obstacles(CLEAR, (True, True, True, True), CliffSectors()) == CLEAR


def test_table_1_turns_away_from_a_cliff_as_from_a_wall() -> None:
    avoidance = CollisionAvoidance(description=CREATE2)
    table = avoidance.table
    ahead = cliffs_as_obstacles(CLEAR, (False, True, True, False), avoidance.cliff_sectors)
    left, right, frwd, bkwd = ahead.labels
    assert table.decide(left, right, frwd, bkwd, "forward") is not None  # a turn, not on
    side = cliffs_as_obstacles(CLEAR, (False, False, False, True), avoidance.cliff_sectors)
    assert table.decide(*side.labels, "forward") is CommandName.TURN_LEFT  # away from the right


def test_a_cliff_is_backed_away_from_then_turned_away_from() -> None:
    sectors = CliffSectors.of(CREATE2)
    back, left, right = CommandName.GO_BKWD, CommandName.TURN_LEFT, CommandName.TURN_RIGHT
    assert cliff_response((False,) * 4, sectors) is None
    assert cliff_response((False, True, False, False), sectors) == (back, right)
    assert cliff_response((False, True, True, False), sectors) == (back, left)
    assert cliff_response((True, False, False, False), sectors) == (back, right)
    assert cliff_response((False, False, False, True), sectors) == (back, left)
    behind = CliffSectors(bkwd=frozenset({0}), frwd=frozenset({1}))
    assert cliff_response((True, False), behind) == (CommandName.GO_FRWD, right)
    assert cliff_response((True, True), behind) == (CommandName.STOP, right)


# -- the sensing task's frames -------------------------------------------------------


async def frames_of(robot: SimulatedRobot, count: int) -> list[Frame]:
    seen: list[Frame] = []
    async with Server(robot) as server, SensorHub(server) as hub:
        hub.on_frame(seen.append)
        await asyncio.sleep(count * hub.config.period + 0.01)
    return seen[:count]


def test_the_hub_puts_the_create2s_cliffs_in_each_frame_and_none_for_the_labmate() -> None:
    world = World.from_dict(LANDING)
    create2 = SimulatedRobot(world, description=CREATE2)
    create2.place(3.0 - 0.15, 1.5, 0.0)  # facing the stairs at their edge
    frames = clock.run(frames_of(create2, 3))
    for frame in frames:
        assert frame.cliffs is not None and frame.cliffs.seen == (False, True, True, False)
        assert frame.cliffs.time <= frame.time and "cliffs" not in frame.errors

    labmate = SimulatedRobot(World.from_dict({**LANDING, "start": {"x": 1.0, "y": 1.5}}))
    assert labmate.cliff_count == 0 and cliff_reader(labmate) is None
    assert all(frame.cliffs is None for frame in clock.run(frames_of(labmate, 3)))
    assert cliff_reader(RecordingRobot()) is None  # no read_cliffs at all: none either


# -- the simulated Create 2 at the stairs ----------------------------------------------


async def towards_the_stairs(
    seed: int, heading_deg: float, avoidance: CollisionAvoidance, limit: float = 60.0
) -> tuple[int, float, bool]:
    """Navigator and collision avoidance drive the simulated Create 2 at the stairs
    for ``limit`` virtual seconds: ``(frames with a cliff seen, the largest x of the
    centre, whether a wheel ever dropped)``, checked at every frame."""
    world = World.from_dict(LANDING)
    robot = SimulatedRobot(world, seed=seed, description=CREATE2)
    robot.place(1.0, 1.5, math.radians(heading_deg))
    seen = 0
    furthest = -math.inf
    dropped = False

    def check(frame: Frame) -> None:
        nonlocal seen, furthest, dropped
        pose = robot.true_pose
        seen += frame.cliffs is not None and frame.cliffs.any
        furthest = max(furthest, pose.x)
        dropped = dropped or any(wheels_dropped(world, CREATE2, pose))

    async with Server(robot) as server, SensorHub(server) as hub:
        hub.on_frame(check)
        hub.attach(avoidance)
        hub.attach(Navigator(speed=0.3))
        await asyncio.sleep(limit)
    return seen, furthest, dropped


@pytest.mark.parametrize(("seed", "heading_deg"), [(1, 0.0), (2, 25.0), (3, -40.0), (4, 60.0)])
def test_the_simulated_create2_does_not_drive_down_the_stairs(
    seed: int, heading_deg: float
) -> None:
    avoidance = CollisionAvoidance(description=CREATE2)
    seen, furthest, dropped = clock.run(towards_the_stairs(seed, heading_deg, avoidance))
    assert seen > 0  # it did come to the edge
    assert not dropped and furthest < 3.0  # and stayed on the landing


def test_without_the_cliffs_it_would_have_driven_down_them() -> None:
    """The same run, collision avoidance blind to cliffs: the stairs are no wall to
    the light bumpers, so the run above is not passing by chance."""
    avoidance = CollisionAvoidance(description=CREATE2)
    avoidance.cliff_sectors = CliffSectors()
    _, furthest, dropped = clock.run(towards_the_stairs(1, 0.0, avoidance, limit=20.0))
    assert dropped and furthest > 3.0


# -- the Create 2 driver -------------------------------------------------------------


class Switches:
    """What the emulator's cliff sensors and wheel-drop switches report."""

    def __init__(self) -> None:
        self.now = Hazards()

    def __call__(self) -> Hazards:
        return self.now


async def until(condition: Callable[[], bool], within: float = 10.0) -> None:
    """Wait for ``condition`` (a generous bound: real I/O on a busy machine)."""
    async with asyncio.timeout(within):
        while not condition():  # noqa: ASYNC110 (a condition on several objects, no event)
            await asyncio.sleep(0.01)


def test_the_create2_driver_reads_the_streams_cliff_bits_into_the_frames() -> None:
    async def main() -> None:
        sim = SimulatedRobot(World.from_dict(LANDING), realtime=True, description=CREATE2)
        hazards = Switches()
        async with (
            serve_create2(sim, hazards=hazards) as served,
            Create2Robot(served.path, full=True) as robot,  # Full: no fall back to Passive
            Server(robot) as server,
            SensorHub(server) as hub,
        ):
            assert cliff_reader(robot) is not None
            await until(lambda: hub.latest is not None and hub.latest.cliffs is not None)
            hazards.now = Hazards(cliffs=(False, False, True, True))
            seen = (False, False, True, True)

            def shows() -> bool:
                cliffs: CliffState | None = hub.latest.cliffs if hub.latest else None
                return cliffs is not None and cliffs.seen == seen

            await until(shows)
            seen = (False,) * 4
            hazards.now = Hazards()
            await until(shows)

    asyncio.run(asyncio.wait_for(main(), 30.0))
