"""PioneerRobot over the ARCOS emulator (the simulator behind it), on a real
pseudo-terminal and a real TCP socket, in real time: connecting, the command
mapping confirmed from the SIPs, a robot left open, a lost link."""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager

import pytest
import serial_asyncio

from commanding_sensors import Command
from commanding_sensors.description import load_description
from commanding_sensors.pioneer import LinkState, PioneerRobot, serve
from commanding_sensors.pioneer.protocol import Op, encode_command
from commanding_sensors.robot import Motion, RobotError, RobotState
from commanding_sensors.sim import SimulatedRobot, World

WORLD = "examples/worlds/hallway.toml"
P3DX = load_description("p3dx")
WAIT = 10.0


def simulator() -> SimulatedRobot:
    return SimulatedRobot(World.from_toml(WORLD), seed=1, realtime=True, description=P3DX)


async def until(condition: Callable[[], bool], what: str) -> None:
    """Poll ``condition`` (the state of real I/O, which sends no event) until it holds."""
    async with asyncio.timeout(WAIT):
        while True:
            if condition():
                return
            await asyncio.sleep(0.05)


@asynccontextmanager
async def pioneer(where: str, confirm_timeout: float = 0.6) -> AsyncIterator[PioneerRobot]:
    async with PioneerRobot(where, connect_timeout=WAIT, confirm_timeout=confirm_timeout) as robot:
        yield robot


@pytest.mark.parametrize("transport", ["pty", "tcp"])
async def test_commands_are_confirmed_from_the_sips(transport: str) -> None:
    sim = simulator()
    tcp = ("127.0.0.1", 0) if transport == "tcp" else None
    async with sim, serve(sim, tcp) as served, pioneer(served.path, confirm_timeout=2.0) as robot:
        assert robot.name == "commanding-sensors" and robot.link is LinkState.UP
        state = await robot.read_state()
        assert state.pose == (0.0, 0.0, 0.0) and state.motion is Motion.STOPPED
        await robot.execute(Command.go_forward(0.3))
        await until(lambda: sim.true_pose.x > served_start_x(sim) + 0.1, "moving on")
        assert (await robot.read_state()).motion is Motion.FORWARD
        await robot.execute(Command.turn_left(45))
        assert (await robot.read_state()).motion is Motion.ROTATING
        turned = await wait_until_not_rotating(robot)
        assert turned.pose.heading == pytest.approx(math.radians(45), abs=math.radians(4))
        await robot.execute(Command.velocity(0.0, 0.4))
        await robot.execute(Command.stop())
        await robot.execute(Command.reset())
        assert math.hypot(*(await robot.read_state()).pose[:2]) < 0.05
        scan = await robot.read_sonars()
        assert len(scan.ranges) == 16 and len(scan.times) == 16
        assert any(math.isfinite(r) for r in scan.ranges)
        bumpers = await robot.read_bumpers()
        assert len(bumpers.pressed) == 10 and not bumpers.any
        assert (await robot.read_infrared()).ranges == ()
        assert robot.stats.unconfirmed == 0 and robot.stats.checksum_errors == 0
        sent = robot.stats.commands
    # Each command was sent once, and the emulator carried each out once.
    counts = served.emulator.stats.commands
    assert counts.get("DHEAD") == 1 and counts.get("SETO") == 1
    assert sent == 5  # GO, TURN, VELOCITY, STOP, RESET
    assert robot.stats.commands == 6  # and the stop on leaving
    assert sim.motion is Motion.STOPPED


def served_start_x(sim: SimulatedRobot) -> float:
    return sim.world.start[0]


async def wait_until_not_rotating(robot: PioneerRobot) -> RobotState:
    async with asyncio.timeout(WAIT):
        while True:
            state = await robot.read_state()
            if state.motion is not Motion.ROTATING:
                return state
            await asyncio.sleep(0.05)


async def test_a_faster_baud_rate_is_asked_for_with_hostbaud() -> None:
    sim = simulator()
    async with sim, serve(sim) as served:
        async with PioneerRobot(served.path, switch_baud=115200, connect_timeout=WAIT) as robot:
            await robot.execute(Command.go_forward(0.2))
            assert robot.stats.sent.get("HOSTBAUD") == 1
    assert served.emulator.stats.commands.get("HOSTBAUD") == 1


async def test_a_robot_left_open_is_closed_and_synced_again() -> None:
    sim = simulator()
    async with sim, serve(sim) as served:
        # An earlier host opened the robot and went away without CLOSE.
        _, writer = await serial_asyncio.open_serial_connection(url=served.path)
        for n in (0, 1, 2):
            writer.write(encode_command(n))
            await asyncio.sleep(0.2)
        writer.write(encode_command(Op.OPEN))
        await until(lambda: served.emulator.stats.sips > 2, "SIPs")
        writer.close()
        async with pioneer(served.path) as robot:
            assert robot.stats.recoveries >= 1
            await robot.execute(Command.go_forward(0.2))
        assert served.emulator.stats.sessions == 2


async def test_a_lost_link_reports_stopped_fails_commands_and_comes_back() -> None:
    sim = simulator()
    links: list[LinkState] = []
    async with sim:
        async with serve(sim, ("127.0.0.1", 0)) as served:
            port = int(served.path.rsplit(":", 1)[1])
            robot = PioneerRobot(
                served.path, connect_timeout=WAIT, backoff=(0.1, 0.5), on_link=links.append
            )
            await robot.__aenter__()
            await robot.execute(Command.go_forward(0.2))
        # The emulator is gone (it stopped the robot): the driver reports stopped.
        try:
            await until(lambda: robot.link is not LinkState.UP, "link down")
            state = await robot.read_state()
            assert state.motion is Motion.STOPPED and state.linear == 0.0
            with pytest.raises(RobotError, match="not sent"):
                await robot.execute(Command.go_forward(0.2))
            await robot.stop()  # with the link down: returns (the watchdog stops it)
            async with serve(sim, ("127.0.0.1", port)):
                await until(lambda: robot.link is LinkState.UP, "link back")
                await robot.execute(Command.go_forward(0.2))
                assert robot.stats.reconnects == 1
        finally:
            await robot.aclose()
    assert LinkState.DOWN in links and links[-1] is LinkState.CLOSED
