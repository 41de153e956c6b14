"""The runner and the emulator agree on the world (issue 14): the emulator names
its world and a digest in WELCOME, and a run in another world refuses to start.
A real pseudo-terminal, the real emulator and driver."""

from __future__ import annotations

import pytest

from commanding_sensors import RobotError, SimulatedRobot, World, clock
from commanding_sensors.serial.codec import Codec
from commanding_sensors.serial.emulator import serve
from commanding_sensors.serial.messages import WORLD_DIGEST_SIZE, Welcome
from commanding_sensors.tooling.runner import run, world_identity
from examples import experiment1, experiment2

HALLWAY = World.from_toml(experiment1.EXPERIMENT.world)
ROOM = World.from_toml(experiment2.EXPERIMENT.world)


def test_a_world_digest_is_of_its_contents() -> None:
    name, digest = world_identity(HALLWAY)
    assert name == "hallway" and len(digest) == WORLD_DIGEST_SIZE
    assert world_identity(World.from_toml(experiment1.EXPERIMENT.world)) == (name, digest)
    assert world_identity(ROOM)[1] != digest


@pytest.mark.parametrize(
    "welcome",
    [
        Welcome(3, 24, 8, 8),
        Welcome(3, 24, 8, 8, "hallway", bytes(range(8))),
        Welcome(3, 24, 8, 8, "é", b"\xff" * 8),
    ],
)
def test_welcome_round_trips_with_and_without_a_world(welcome: Welcome) -> None:
    codec = Codec()
    [received] = codec.feed(codec.encode(7, welcome))
    assert received.message == welcome


def _over_serial(served_world: World, run_world: World) -> None:
    async def go() -> None:
        robot = SimulatedRobot(served_world, seed=1, realtime=True)
        async with robot, serve(robot, world=world_identity(served_world)) as served:
            await run(
                experiment1.EXPERIMENT,
                world=run_world,
                duration=1.0,
                robot=f"serial:{served.path}",
                realtime=True,
            )

    clock.run(go(), realtime=True)


def test_a_run_against_another_world_refuses_to_start() -> None:
    with pytest.raises(RobotError, match="serves the world 'wall_between'") as caught:
        _over_serial(ROOM, HALLWAY)
    assert "hallway" in str(caught.value)


def test_a_run_in_the_served_world_starts() -> None:
    _over_serial(HALLWAY, HALLWAY)


def test_a_port_that_does_not_exist_fails_at_once() -> None:
    from commanding_sensors import SerialRobot

    async def go() -> None:
        async with SerialRobot("/nonexistent/port", connect_timeout=60.0):
            pass

    with pytest.raises(RobotError, match="no such port"):
        clock.run(go(), realtime=True)  # not after the 60 s of connect_timeout
