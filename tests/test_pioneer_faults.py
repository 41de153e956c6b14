"""PioneerRobot through the fault-injecting relay (bytes corrupted, dropped, the line
cut for longer than the firmware's watchdog), on a pty and on TCP: the robot ends
stopped, every command the emulator carried out was sent that many times (none ran
twice), and every command got a truthful answer (confirmed or failed)."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

import pytest

from commanding_sensors import Command
from commanding_sensors.description import load_description
from commanding_sensors.pioneer import LinkState, PioneerRobot, serve
from commanding_sensors.robot import Motion, RobotError
from commanding_sensors.serial.relay import Faults, FaultyRelay
from commanding_sensors.sim import SimulatedRobot, World

WORLD = "examples/worlds/hallway.toml"
P3DX = load_description("p3dx")
WAIT = 10.0
MOTION = ("VEL", "RVEL", "DHEAD", "SETO", "ESTOP", "STOP")

PROGRAM = [
    Command.go_forward(0.2),
    Command.turn_left(10),
    Command.velocity(0.1, 0.2),
    Command.stop(),
    Command.go_backward(0.1),
    Command.turn_right(10),
]


async def until(condition: Callable[[], bool]) -> None:
    async with asyncio.timeout(WAIT):
        while True:
            if condition():
                return
            await asyncio.sleep(0.05)


@pytest.mark.parametrize("transport", ["pty", "tcp"])
async def test_under_the_relays_faults_the_robot_ends_stopped_and_nothing_runs_twice(
    transport: str,
) -> None:
    sim = SimulatedRobot(World.from_toml(WORLD), seed=1, realtime=True, description=P3DX)
    tcp = ("127.0.0.1", 0) if transport == "tcp" else None
    listen = ("127.0.0.1", 0) if transport == "tcp" else None
    faults = Faults(corrupt=0.002, drop=0.002)
    outcomes = {"confirmed": 0, "failed": 0}
    links: list[LinkState] = []
    async with sim, serve(sim, tcp) as served:
        async with FaultyRelay(served.path, faults, seed=3, listen=listen) as relay:
            robot = PioneerRobot(
                relay.path, connect_timeout=WAIT, backoff=(0.1, 0.5), on_link=links.append
            )
            async with robot:
                for i in range(24):
                    if i == 8:
                        relay.cut(2.5)  # beyond the firmware's 2 s watchdog
                    try:
                        await robot.execute(PROGRAM[i % len(PROGRAM)])
                        outcomes["confirmed"] += 1
                    except RobotError:
                        outcomes["failed"] += 1
                    await asyncio.sleep(0.25)
                await until(lambda: robot.link is LinkState.UP)
                for _ in range(10):  # a client submitting again until one is confirmed
                    try:
                        await robot.execute(Command.go_forward(0.2))
                        break
                    except RobotError:
                        await asyncio.sleep(0.2)
                await until(lambda: sim.motion is Motion.FORWARD)
                # The line goes dead for good while the robot moves.
                relay.cut()
                await until(lambda: robot.link is not LinkState.UP)
                assert (await robot.read_state()).motion is Motion.STOPPED
            stats = robot.stats
        # The firmware's watchdog stopped the robot the host could no longer reach.
        await until(lambda: sim.motion is Motion.STOPPED)
        assert served.emulator.stats.watchdog_stops >= 1
    carried_out = served.emulator.stats.commands
    for name in MOTION:
        assert carried_out.get(name, 0) <= stats.sent.get(name, 0), name
    assert outcomes["confirmed"] + outcomes["failed"] == 24
    assert outcomes["confirmed"] > 0 and outcomes["failed"] > 0
    assert stats.confirmed + stats.unconfirmed == stats.commands
    assert stats.link_losses >= 2 and stats.reconnects >= 1
    assert LinkState.DOWN in links
