"""The driver and the emulator over real pseudo-terminals (no mocks).

Each test runs on a fresh ordinary (real-time) event loop: a pty's bytes arrive in
real time, whatever loop the rest of the suite uses.  Nothing asserts on how long
anything took; waits are bounded only so a broken build fails instead of hanging.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import math
import os
import subprocess
import sys
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest

from commanding_sensors import (
    BumperState,
    Command,
    InfraredScan,
    Motion,
    Pose,
    RobotError,
    SonarScan,
)
from commanding_sensors.robot import LinkState
from commanding_sensors.serial.codec import Codec
from commanding_sensors.serial.driver import SerialRobot
from commanding_sensors.serial.emulator import Emulator, serve
from commanding_sensors.serial.link import PseudoTerminal, open_link
from commanding_sensors.serial.messages import (
    VERSION,
    Ack,
    Execute,
    Hello,
    Read,
    Reading,
    Sonars,
    Welcome,
)
from commanding_sensors.testing import RecordingRobot

ROOT = Path(__file__).resolve().parent.parent
FAST: dict[str, Any] = {"timeout": 0.2, "backoff": (0.02, 0.2), "connect_timeout": 5.0}


def real_time(test: Callable[..., Awaitable[None]]) -> Callable[..., None]:
    """Run an async test on its own ordinary event loop."""

    @functools.wraps(test)
    def run(*args: Any, **kwargs: Any) -> None:
        asyncio.run(asyncio.wait_for(test(*args, **kwargs), 30))

    return run


async def eventually(condition: Callable[[], bool]) -> None:
    """Poll until ``condition`` holds (the test's own timeout bounds the wait)."""
    while True:
        if condition():
            return
        await asyncio.sleep(0.01)


class Readings(RecordingRobot):
    """A recording robot with readings worth sending."""

    async def read_sonars(self) -> SonarScan:
        now = asyncio.get_running_loop().time()
        ranges = (*(0.5 + 0.1 * i for i in range(23)), math.inf)
        times = tuple(now - 0.01 * (24 - i) for i in range(24))
        return SonarScan(time=now, ranges=ranges, times=times, pose=Pose(1.25, -0.5, 0.75))

    async def read_infrared(self) -> InfraredScan:
        now = asyncio.get_running_loop().time()
        return InfraredScan(time=now - 0.05, ranges=(0.12,) + (math.inf,) * 7)

    async def read_bumpers(self) -> BumperState:
        now = asyncio.get_running_loop().time()
        return BumperState(time=now, pressed=(False, True) + (False,) * 6)


@real_time
async def test_every_request_round_trips() -> None:
    robot = Readings()
    commands = [
        Command.reset(),
        Command.go_forward(0.3),
        Command.go_backward(0.25),
        Command.turn_left(15.0),
        Command.turn_right(90.0),
        Command.velocity(-0.2, 0.5),
    ]
    async with serve(robot) as served, SerialRobot(served.path, **FAST) as driver:
        assert driver.welcome == Welcome(VERSION, 24, 8, 8)
        for command in commands:
            await driver.execute(command)
        assert robot.executed == commands
        state = await driver.read_state()
        assert (state.linear, state.angular, state.motion) == (-0.2, 0.5, Motion.BACKWARD)
        await driver.stop()
        assert robot.stops >= 2  # HELLO stopped it, then STOP
        assert (await driver.read_state()).motion is Motion.STOPPED

        scan = await driver.read_sonars()
        after = asyncio.get_running_loop().time()
        assert scan.ranges[:3] == (0.5, 0.6, 0.7) and scan.ranges[23] == math.inf
        assert scan.pose == Pose(1.25, -0.5, 0.75)
        assert scan.times[0] < scan.times[23] <= scan.time <= after
        # The firing times keep their spacing (ages to the millisecond), however slow.
        assert scan.times[23] - scan.times[0] == pytest.approx(0.23, abs=0.0021)
        ir = await driver.read_infrared()
        assert ir.ranges == (0.12,) + (math.inf,) * 7 and ir.time <= after
        bumpers = await driver.read_bumpers()
        assert bumpers.pressed == (False, True) + (False,) * 6 and bumpers.any
        stats = driver.stats
        assert stats.frames_received > 10 and stats.checksum_errors == 0
        # Every request was answered once (a retry, on a slow machine, is answered too).
        assert stats.frames_sent - stats.retries == served.emulator.stats.requests
    assert driver.link is LinkState.CLOSED


@real_time
async def test_a_refusal_is_a_robot_error_with_its_reason() -> None:
    robot = RecordingRobot(fail_on=lambda c: c.name == "TURN-LEFT")
    async with serve(robot) as served, SerialRobot(served.path, **FAST) as driver:
        with pytest.raises(RobotError, match="ROBOT_ERROR refused TURN-LEFT"):
            await driver.execute(Command.turn_left(30.0))
        await driver.execute(Command.go_forward(0.1))
        assert driver.link is LinkState.UP
    assert robot.executed == [Command.go_forward(0.1)]


@real_time
async def test_a_repeated_command_is_answered_not_executed_again() -> None:
    robot = RecordingRobot()
    codec = Codec()
    replies: list[Any] = []
    got = asyncio.Event()

    def on_data(data: bytes) -> None:
        replies.extend(codec.feed(data))
        got.set()

    async def until(count: int) -> None:
        while len(replies) < count:
            got.clear()
            await got.wait()

    async with serve(robot) as served:
        port = await open_link(served.path, on_data, lambda exc: None)
        try:
            port.write(codec.encode(7, Execute(Command.go_forward(0.2))))
            await until(1)
            assert replies[0].message.code.name == "NOT_CONNECTED"
            port.write(codec.encode(8, Hello(session=5)))
            go = codec.encode(9, Execute(Command.go_forward(0.2)))
            port.write(go + go)  # the copy comes while the first is in progress: ignored
            await until(3)
            port.write(go)  # a later copy: the remembered reply is sent again
            await until(4)
        finally:
            port.close()
    assert [r.seq for r in replies] == [7, 8, 9, 9]
    assert all(r.message == Ack() for r in replies[2:])
    assert robot.executed == [Command.go_forward(0.2)]
    assert served.emulator.stats.duplicates == 2


class Held(RecordingRobot):
    """A recording robot whose commands take until the test lets them go."""

    def __init__(self) -> None:
        super().__init__()
        self.release = asyncio.Event()

    async def execute(self, command: Command) -> None:
        self.executing = True
        await self.release.wait()
        await super().execute(command)


@real_time
async def test_stop_overtakes_a_slow_command() -> None:
    robot = Held()
    async with serve(robot) as served, SerialRobot(served.path, **FAST | {"retries": 50}) as d:
        going = asyncio.ensure_future(d.execute(Command.go_forward(0.3)))
        await eventually(lambda: robot.executing)
        await d.stop()  # answered while the command is still being carried out
        assert robot.stops_while_executing == 1 and not going.done()
        robot.release.set()
        await going
    assert robot.executed == [Command.go_forward(0.3)]


@real_time
async def test_the_watchdog_stops_a_robot_left_moving() -> None:
    robot = RecordingRobot()
    async with (
        serve(robot, watchdog=0.2) as served,
        SerialRobot(served.path, keepalive=None, **FAST) as driver,
    ):
        await driver.execute(Command.go_forward(0.3))
        await eventually(lambda: not robot.moving)
        assert served.emulator.stats.watchdog_stops == 1


@real_time
async def test_keepalive_feeds_the_watchdog() -> None:
    robot = RecordingRobot()
    async with (
        serve(robot, watchdog=5.0) as served,
        SerialRobot(served.path, keepalive=0.05, **FAST) as driver,
    ):
        await driver.execute(Command.go_forward(0.3))
        pings = driver.stats.frames_sent
        await eventually(lambda: driver.stats.frames_sent >= pings + 30)
        assert robot.moving and served.emulator.stats.watchdog_stops == 0


@real_time
async def test_a_restarted_controller_is_noticed_and_the_link_recovers() -> None:
    robot = RecordingRobot()
    states: list[LinkState] = []
    cable = PseudoTerminal()  # outlives both emulators, as a cable outlives a reboot
    driver = SerialRobot(cable.path, keepalive=None, on_link=states.append, **FAST)
    try:
        async with serve(robot, cable) as first:
            await driver.__aenter__()
            await driver.execute(Command.go_forward(0.3))
            assert first.emulator.stats.sessions == 1
        async with serve(robot, cable) as second:
            # A new controller on the same cable: it does not know this session.
            with pytest.raises(RobotError, match="NOT_CONNECTED"):
                await driver.execute(Command.go_forward(0.4))
            await driver.wait_for(LinkState.UP)
            assert second.emulator.stats.sessions == 1
            assert not robot.moving  # HELLO stopped it
            await driver.execute(Command.go_forward(0.5))
            assert driver.stats.reconnects == 1
            await driver.aclose()
    finally:
        cable.close()
    assert [c.speed for c in robot.executed] == [0.3, 0.5]
    assert states[:4] == [LinkState.CONNECTING, LinkState.UP, LinkState.DOWN, LinkState.CONNECTING]


@real_time
async def test_a_lost_port_is_reopened_with_backoff(tmp_path: Path) -> None:
    robot = RecordingRobot()
    port = tmp_path / "ttyROBOT"  # a stable name, as udev's /dev/serial/by-id gives
    async with serve(robot) as first:
        port.symlink_to(first.path)
        driver = SerialRobot(str(port), **FAST)
        await driver.__aenter__()
        await driver.execute(Command.go_forward(0.3))
    # The first emulator closed its pty: the driver's port fails.
    await driver.wait_for(LinkState.DOWN)
    with pytest.raises(RobotError, match="link down"):
        await driver.execute(Command.go_forward(0.4))
    async with serve(robot) as second:
        os.unlink(port)
        port.symlink_to(second.path)
        await driver.wait_for(LinkState.UP)
        await driver.execute(Command.go_forward(0.5))
        assert driver.stats.reconnects == 1 and driver.stats.link_losses == 1
        await driver.aclose()
    assert [c.speed for c in robot.executed] == [0.3, 0.5]


@real_time
async def test_no_port_no_link(tmp_path: Path) -> None:
    with pytest.raises(RobotError, match="no such port"):  # at once (issue 14)
        async with SerialRobot(str(tmp_path / "nothing"), connect_timeout=0.3):
            pass


@real_time
async def test_frames_round_trip_over_a_loop_port() -> None:
    """``loop://`` has no file descriptor: its link reads and writes in threads."""
    codec = Codec()
    received: list[Any] = []
    lost: list[Exception | None] = []
    messages: list[Any] = [
        Hello(),
        Execute(Command.go_forward(0.3)),
        Read(Reading.SONARS),
        Ack(),
        Welcome(1, 24, 8, 8),
        Sonars(0.012, Pose(1.5, -2.25, 0.5), (0.5,) * 23 + (math.inf,), (0.001,) * 24),
    ] * 20  # more than one read's worth of bytes
    port = await open_link("loop://", lambda data: received.extend(codec.feed(data)), lost.append)
    try:
        for seq, message in enumerate(messages):
            port.write(codec.encode(seq, message))
        await eventually(lambda: len(received) >= len(messages))
    finally:
        port.close()
    await eventually(lambda: bool(lost))
    assert [r.seq for r in received] == list(range(len(messages)))
    assert [r.message for r in received] == messages
    assert lost == [None] and codec.stats.checksum_errors == 0


@real_time
async def test_a_loop_port_opens_but_finds_no_robot() -> None:
    """A ``loop://`` port echoes the driver's own requests: it opens, no echo is
    taken for a reply, and the robot is reported unreachable, never up."""
    states: list[LinkState] = []
    driver = SerialRobot(
        "loop://",
        115200,
        timeout=0.05,
        retries=1,
        connect_timeout=2.0,  # a hang guard: the echoes come long before
        on_link=states.append,
    )
    entering = asyncio.ensure_future(driver.__aenter__())
    await eventually(lambda: driver.stats.echoes >= 2)  # HELLO went out and came back
    assert driver.link is not LinkState.UP
    with pytest.raises(RobotError, match="no pose known"):
        await driver.read_state()
    with pytest.raises(RobotError, match="not sent"):
        await driver.execute(Command.go_forward(0.3))
    with pytest.raises(RobotError, match="no link"):
        await entering
    stats = driver.stats
    assert stats.frames_received == stats.echoes > 0 and stats.timeouts > 0
    assert LinkState.UP not in states and driver.link is LinkState.CLOSED


@real_time
async def test_a_socket_port_reaches_the_emulator() -> None:
    """``socket://`` (a file descriptor: pyserial-asyncio watches it) to an
    emulator behind a TCP server on this machine."""
    robot = Readings()
    emulator = Emulator(robot)

    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        runner = asyncio.ensure_future(emulator.run(writer.write))
        try:
            while data := await reader.read(1024):
                emulator.feed(data)
        finally:
            runner.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await runner
            writer.close()

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    host, port = server.sockets[0].getsockname()[:2]
    async with server, SerialRobot(f"socket://{host}:{port}", **FAST) as driver:
        await driver.execute(Command.go_forward(0.2))
        assert (await driver.read_state()).motion is Motion.FORWARD
        assert (await driver.read_sonars()).ranges[:2] == (0.5, 0.6)
    assert robot.executed == [Command.go_forward(0.2)]


def emulator_process(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "commanding_sensors.emulator", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )


@pytest.mark.parametrize(
    "args",
    [["--robot", "recording"], ["--world", str(ROOT / "examples" / "worlds" / "hallway.toml")]],
    ids=["recording", "simulator"],
)
def test_the_emulator_command_prints_a_port_that_works(args: list[str]) -> None:
    process = emulator_process(*args)
    try:
        assert process.stdout is not None
        path = process.stdout.readline().strip()
        assert path.startswith("/dev/")

        async def drive() -> None:
            async with SerialRobot(path, **FAST) as driver:
                await driver.execute(Command.go_forward(0.2))
                assert (await driver.read_state()).motion is Motion.FORWARD
                assert len((await driver.read_sonars()).ranges) == 24

        real_time(drive)()
    finally:
        process.terminate()
        assert process.wait(10) == 0
