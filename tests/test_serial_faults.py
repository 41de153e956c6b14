"""Faults on the line, through the fault-injecting relay between two real
pseudo-terminals: corrupted, dropped and delayed bytes, and a cut line.

For every fault the same three things must hold: no command is executed twice;
every verdict is truthful (a command ``execute`` returned from was executed
exactly once, and one that raised and was executed anyway was followed by a stop
before anything else moved the robot); and the run ends with the robot stopped or
the link recovered.  Which bytes are hit is seeded; nothing asserts on time.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

import pytest
from test_serial import eventually, real_time

from commanding_sensors import Command, Motion, Pose, RobotError, RobotState
from commanding_sensors.robot import LinkState
from commanding_sensors.serial.driver import SerialRobot
from commanding_sensors.serial.emulator import serve
from commanding_sensors.serial.relay import Faults, FaultyRelay
from commanding_sensors.testing import RecordingRobot

DRIVER: dict[str, Any] = {
    "baudrate": 115200,
    "timeout": 0.05,
    "retries": 3,
    "keepalive": 0.1,
    "backoff": (0.02, 0.1),
}


class LoggingRobot(RecordingRobot):
    """Keeps one ordered log of commands executed and stops."""

    def __init__(self) -> None:
        super().__init__(on_execute=lambda c: self.log.append(c))
        self.log: list[Command | str] = []

    async def stop(self) -> None:
        self.log.append("stop")
        await super().stop()


def check_truthful(robot: LoggingRobot, accepted: list[Command], failed: list[Command]) -> None:
    executed = [c for c in robot.log if isinstance(c, Command)]
    assert len(executed) == len(set(executed)), "a command was executed twice"
    assert all(c in executed for c in accepted), "an accepted command was not executed"
    for command in failed:
        if command in robot.log:
            after = robot.log[robot.log.index(command) + 1 :]
            assert after and after[0] == "stop", f"{command} failed, ran, and was not stopped"


async def execute(
    driver: SerialRobot, command: Command, accepted: list[Command], failed: list[Command]
) -> None:
    """Once the link is up, execute ``command``; file it as accepted or failed."""
    async with asyncio.timeout(10):
        await driver.wait_for(LinkState.UP)
    try:
        await driver.execute(command)
    except RobotError:
        failed.append(command)
    else:
        accepted.append(command)


async def run_commands(driver: SerialRobot, count: int) -> tuple[list[Command], list[Command]]:
    accepted: list[Command] = []
    failed: list[Command] = []
    for i in range(count):
        await execute(driver, Command.go_forward(round(0.001 * (i + 1), 3)), accepted, failed)
        if i % 5 == 4:
            try:
                await driver.read_state()
            except RobotError:
                pass
    return accepted, failed


@pytest.mark.parametrize(
    ("faults", "seed"),
    [
        (Faults(corrupt=0.01), 1),
        (Faults(drop=0.01), 2),
        (Faults(delay=0.004, delay_time=0.1), 3),
        (Faults(cut=0.004, cut_time=0.3), 4),
        (Faults(corrupt=0.005, drop=0.005, delay=0.002, delay_time=0.1, cut=0.0005), 5),
    ],
    ids=["corrupt", "drop", "delay", "cut", "mixed"],
)
@real_time
async def test_faults_never_double_execute_nor_lie(faults: Faults, seed: int) -> None:
    robot = LoggingRobot()
    async with (
        serve(robot, watchdog=0.5) as served,
        FaultyRelay(served.path, seed=seed) as relay,
        SerialRobot(relay.path, **DRIVER) as driver,
    ):
        relay.faults = faults
        accepted, failed = await run_commands(driver, 40)
        relay.faults = Faults()
        relay.restore()
        async with asyncio.timeout(10):
            await driver.wait_for(LinkState.UP)
        await driver.stop()  # recovered: the link works, and the robot ends stopped
        assert not robot.moving
        hits = relay.stats.to_robot, relay.stats.to_host
        assert sum(h.corrupted + h.dropped + h.delayed + h.cut for h in hits) > 0
        assert driver.stats.timeouts > 0
    check_truthful(robot, accepted, failed)
    assert len(accepted) + len(failed) == 40 and accepted


@real_time
async def test_a_cut_line_stops_the_robot_and_the_link_recovers() -> None:
    robot = LoggingRobot()
    async with (
        serve(robot, watchdog=0.3) as served,
        FaultyRelay(served.path) as relay,
        SerialRobot(relay.path, **DRIVER) as driver,
    ):
        await driver.execute(Command.go_forward(0.3))
        relay.cut()
        with pytest.raises(RobotError, match="not acknowledged"):
            await driver.execute(Command.go_forward(0.4))
        assert driver.link is not LinkState.UP
        with pytest.raises(RobotError, match="link"):
            await driver.read_sonars()  # refused at once while the link is down
        await eventually(lambda: not robot.moving)  # its watchdog stops it in the silence
        relay.restore()
        async with asyncio.timeout(10):
            await driver.wait_for(LinkState.UP)
        await driver.execute(Command.go_forward(0.5))
        assert driver.stats.reconnects >= 1 and driver.stats.failures >= 1
        assert served.emulator.stats.watchdog_stops >= 1
    assert [c.speed for c in robot.executed] == [0.3, 0.5]


@real_time
async def test_a_retried_command_is_answered_from_memory_not_executed_again() -> None:
    robot = LoggingRobot()
    go = Command.go_forward(0.3)
    async with (
        serve(robot, watchdog=None) as served,
        FaultyRelay(served.path) as relay,
        SerialRobot(relay.path, **DRIVER | {"keepalive": None, "retries": 10_000}) as driver,
    ):
        relay.to_host = Faults(drop=1.0)  # every reply lost until the robot saw copies
        going = asyncio.ensure_future(driver.execute(go))
        await eventually(lambda: served.emulator.stats.duplicates >= 2)
        relay.to_host = Faults()
        await going  # accepted: a remembered ACK came back
        assert driver.stats.retries >= 2
    assert robot.executed == [go]


@real_time
async def test_the_servers_verdicts_over_a_faulty_link_are_truthful() -> None:
    from commanding_sensors import Outcome, Server

    robot = LoggingRobot()
    async with (
        serve(robot, watchdog=0.5) as served,
        FaultyRelay(served.path, Faults(drop=0.005, cut=0.002, cut_time=0.2), seed=6) as relay,
        SerialRobot(relay.path, **DRIVER) as driver,
        Server(driver) as server,
    ):
        client = server.connect("navigator", priority=5)
        verdicts = []
        for i in range(30):
            async with asyncio.timeout(10):
                await driver.wait_for(LinkState.UP)
            verdicts.append(await client.submit(Command.go_forward(round(0.001 * (i + 1), 3))))
        relay.faults = Faults()
    outcomes = {v.outcome for v in verdicts}
    assert outcomes <= {Outcome.ACCEPTED, Outcome.FAILED} and Outcome.ACCEPTED in outcomes
    accepted = [v.command for v in verdicts if v.outcome is Outcome.ACCEPTED]
    failed = [v.command for v in verdicts if v.outcome is Outcome.FAILED]
    check_truthful(robot, accepted, failed)


class Driving(RecordingRobot):
    """A recording robot whose odometry moves on at every read."""

    def __init__(self) -> None:
        super().__init__()
        self.reads = 0

    async def read_state(self) -> RobotState:
        state = await super().read_state()
        self.reads += 1
        return state.model_copy(update={"pose": Pose(0.25 * self.reads, -0.5, 0.125)})


@real_time
async def test_while_the_link_is_down_the_robot_is_reported_stopped(
    caplog: pytest.LogCaptureFixture,
) -> None:
    robot = Driving()
    async with (
        serve(robot, watchdog=0.3) as served,
        FaultyRelay(served.path) as relay,
        SerialRobot(relay.path, **DRIVER) as driver,
    ):
        await driver.execute(Command.go_forward(0.3))
        moving = await driver.read_state()
        assert (moving.motion, moving.linear, moving.pose.x) == (Motion.FORWARD, 0.3, 0.25)
        driver_log = "commanding_sensors.serial.driver"
        with caplog.at_level(logging.WARNING, logger=driver_log):
            relay.cut()
            await eventually(lambda: driver.link is not LinkState.UP)  # the pings went unanswered
            states = [await driver.read_state() for _ in range(5)]
            with pytest.raises(RobotError, match="link"):
                await driver.execute(Command.go_forward(0.4))  # reported failed, truthfully
            await eventually(lambda: not robot.moving)  # the watchdog stopped the real one
        for state in states:
            assert (state.motion, state.linear, state.angular) == (Motion.STOPPED, 0.0, 0.0)
            assert state.pose == moving.pose and state.time >= moving.time
        assert states[-1].time >= states[0].time  # stamped when asked
        logged = [r.getMessage() for r in caplog.records if r.name == driver_log]
        assert sum("reported stopped" in m for m in logged) == 1, "once per outage, not per call"
        assert sum(m.endswith(")") and ": link down (" in m for m in logged) == 1

        relay.restore()
        async with asyncio.timeout(10):
            await driver.wait_for(LinkState.UP)
        assert (await driver.read_state()).motion is Motion.STOPPED  # HELLO stopped it
        await driver.execute(Command.go_forward(0.5))
        again = await driver.read_state()
        assert (again.motion, again.linear) == (Motion.FORWARD, 0.5)
        assert again.pose.x > moving.pose.x  # real readings again
    assert [c.speed for c in robot.executed] == [0.3, 0.5]
