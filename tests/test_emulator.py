"""The emulator's command line and sessions, over real pseudo-terminals and the real
simulator (no mocks): each new session starts at the world's start unless
``--keep-pose``; ``--experiment`` picks the experiment's world wherever the emulator
is started; a bad world is a one-line error and exit status 2.

Each async test runs on its own ordinary (real-time) event loop, bounded so that a
broken build fails instead of hanging.  A driver picks its first sequence number at
random; the tests seed that choice so that which ``HELLO`` continues which session
is the same on every run.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
import select
import subprocess
import sys
from collections.abc import Awaitable, Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from commanding_sensors import Command, Motion, Pose
from commanding_sensors.description import load_description
from commanding_sensors.serial.codec import Codec
from commanding_sensors.serial.driver import SerialRobot
from commanding_sensors.serial.emulator import back_to_start, serve
from commanding_sensors.serial.link import open_link
from commanding_sensors.serial.messages import Execute, Hello, Read, Reading, Status, Welcome
from commanding_sensors.sim import SimulatedRobot
from commanding_sensors.testing import RecordingRobot
from commanding_sensors.tooling.emulator import ROBOTS as FACTORIES
from commanding_sensors.tooling.emulator import (
    Serving,
    experiment_world,
    parse_args,
    serial_server,
)

FAST: dict[str, Any] = {"timeout": 0.2, "backoff": (0.02, 0.2), "connect_timeout": 5.0}
TIMEOUT = 20.0


def real_time(test: Callable[[], Awaitable[None]]) -> None:
    asyncio.run(asyncio.wait_for(test(), TIMEOUT))


@contextlib.contextmanager
def first_seq(seed: int) -> Iterator[None]:
    """Seed the driver's random first sequence number (and restore the generator)."""
    state = random.getstate()
    random.seed(seed)
    try:
        yield
    finally:
        random.setstate(state)


def simulator(*argv: str) -> tuple[Serving, SimulatedRobot]:
    """What the command line serves for ``--robot sim`` and ``argv``."""
    serving = FACTORIES["sim"](parse_args(["--robot", "sim", *argv]))
    assert isinstance(serving.robot, SimulatedRobot)
    return serving, serving.robot


async def drive_away(path: str, seed: int) -> Pose:
    """One session: drive forward for a moment; return the odometry it reported."""
    with first_seq(seed):
        driver = SerialRobot(path, **FAST)
    async with driver:
        await driver.execute(Command.go_forward(0.5))
        await asyncio.sleep(0.8)
        state = await driver.read_state()
    assert state.pose.x > 0.2
    return state.pose


def test_a_new_session_starts_at_the_world_start() -> None:
    serving, robot = simulator("--experiment", "experiment1")
    start = robot.world.start

    async def two_sessions() -> None:
        async with robot, serve(robot, on_session=serving.on_session) as served:
            await drive_away(served.path, seed=1)
            assert robot.true_pose.x > start.x + 0.2
            with first_seq(2):
                second = SerialRobot(served.path, **FAST)
            async with second:
                assert robot.true_pose == start
                state = await second.read_state()
                assert state.pose == Pose(0.0, 0.0, 0.0)  # the odometry starts over too
                assert state.motion is Motion.STOPPED
                assert (state.linear, state.angular) == (0.0, 0.0)
            assert served.emulator.stats.new_sessions == 2

    real_time(two_sessions)


def test_keep_pose_keeps_the_robot_where_the_last_session_left_it() -> None:
    serving, robot = simulator("--experiment", "experiment1", "--keep-pose")
    assert serving.on_session is None
    start = robot.world.start

    async def two_sessions() -> None:
        async with robot, serve(robot, on_session=serving.on_session) as served:
            first = await drive_away(served.path, seed=1)
            with first_seq(2):
                second = SerialRobot(served.path, **FAST)
            async with second:
                assert robot.true_pose.x > start.x + 0.2
                state = await second.read_state()
                assert state.pose.x >= first.x  # the odometry goes on
                while state.motion is not Motion.STOPPED:  # HELLO stopped it: it brakes
                    await asyncio.sleep(0.05)
                    state = await second.read_state()

    real_time(two_sessions)


def test_the_same_driver_coming_back_does_not_start_over() -> None:
    """A ``HELLO`` with the last session's id is its driver reconnecting after an
    outage, whatever its sequence number: the robot is not moved.  Another id is a
    new driver: the robot starts over."""
    serving, robot = simulator("--experiment", "experiment1")
    codec = Codec()
    replies: asyncio.Queue[Any] = asyncio.Queue()

    def on_data(data: bytes) -> None:
        for received in codec.feed(data):
            replies.put_nowait(received)

    async def over_the_wire() -> None:
        async with robot, serve(robot, on_session=serving.on_session) as served:
            link = await open_link(
                served.path,
                on_data,
                lambda exc: None,
            )
            try:

                async def ask(seq: int, message: Any) -> Any:
                    link.write(codec.encode(seq, message))
                    while True:
                        received = await replies.get()
                        if received.seq == seq:
                            return received.message

                assert isinstance(await ask(100, Hello(session=7)), Welcome)
                await ask(101, Execute(Command.go_forward(0.5)))
                await asyncio.sleep(0.5)
                moved = robot.true_pose
                assert moved.x > robot.world.start.x + 0.1
                # Back after many lost requests: the same session.
                assert isinstance(await ask(3000, Hello(session=7)), Welcome)
                assert robot.true_pose.x >= moved.x
                status = await ask(3001, Read(Reading.STATUS))
                assert isinstance(status, Status) and status.pose.x > 0.1
                # Another session id, even numbered on from the last: a new driver.
                assert isinstance(await ask(3002, Hello(session=8)), Welcome)
                assert robot.true_pose == robot.world.start
                status = await ask(3003, Read(Reading.STATUS))
                assert isinstance(status, Status) and status.pose == Pose(0.0, 0.0, 0.0)
                assert served.emulator.stats.sessions == 3
                assert served.emulator.stats.new_sessions == 2
            finally:
                link.close()

    real_time(over_the_wire)


def test_only_a_simulator_is_put_back() -> None:
    assert back_to_start(RecordingRobot()) is None
    serving = FACTORIES["recording"](parse_args(["--robot", "recording"]))
    assert serving.on_session is None


@pytest.mark.parametrize("model", ["labmate", "p3dx", "create2"])
def test_the_welcome_announces_the_served_model_s_sensors(model: str) -> None:
    """Whatever ``--model`` simulates, served over the LABMATE's protocol, its
    ``WELCOME`` counts that model's sonars, infrared sensors and bumpers, and the
    sonar reads carry as many ranges."""
    args = parse_args(["--robot", "sim", "--model", model, "--protocol", "labmate"])
    serving = FACTORIES["sim"](args)
    description = load_description(model)
    counts = (len(description.sonars), len(description.infrared), len(description.bumpers))

    async def hello() -> None:
        async with serial_server(args, serving) as served:
            async with SerialRobot(served.path, **FAST) as driver:
                welcome = driver.welcome
                assert welcome is not None
                assert (welcome.sonars, welcome.infrared, welcome.bumpers) == counts
                assert len((await driver.read_bumpers()).pressed) == counts[2]

    real_time(hello)
    assert counts != (24, 8, 8) or model == "labmate"


def test_each_experiment_has_its_world() -> None:
    for experiment, name in [
        ("experiment1", "hallway.toml"),
        ("experiment2", "wall_between.toml"),
        ("experiment3", "two_doors.toml"),
    ]:
        path = experiment_world(experiment)
        assert path.name == name and path.is_file()
    assert simulator()[1].world.source == simulator("--experiment", "experiment1")[1].world.source


# ---- the command line, as a process ----------------------------------------------


def emulator(*args: str, cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "commanding_sensors.emulator", *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def line(stream: Any) -> str:
    """The next line of ``stream``, waiting a bounded time for it."""
    ready, _, _ = select.select([stream], [], [], TIMEOUT)
    assert ready, "no line in time"
    return str(stream.readline()).strip()


def test_the_experiment_option_serves_its_world_from_anywhere(tmp_path: Path) -> None:
    process = emulator("--experiment", "experiment2", cwd=tmp_path)
    try:
        served = line(process.stderr)
        path = line(process.stdout)  # the port is still the first line of stdout
        assert path.startswith("/dev/")
        assert "wall_between.toml" in served
        assert "start x=2 m, y=4 m, heading 0°" in served  # wall_between's start

        async def drive() -> None:
            async with SerialRobot(path, **FAST) as driver:
                state = await driver.read_state()
                assert state.motion is Motion.STOPPED
                scan = await driver.read_sonars()
                assert len(scan.ranges) == 24 and any(math.isfinite(r) for r in scan.ranges)

        real_time(drive)
    finally:
        process.terminate()
        assert process.wait(TIMEOUT) == 0


@pytest.mark.parametrize(
    ("content", "says"),
    [(None, "cannot read"), ('[start]\nx = "left"\n', "missing.toml")],
    ids=["missing", "bad"],
)
def test_a_bad_world_is_a_one_line_error(tmp_path: Path, content: str | None, says: str) -> None:
    world = tmp_path / "missing.toml"
    if content is not None:
        world.write_text(content)
    process = emulator("--world", str(world), cwd=tmp_path)
    try:
        out, err = process.communicate(timeout=TIMEOUT)
    finally:
        process.kill()
        process.wait(TIMEOUT)
    assert process.returncode == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ") and says in lines[0]
    assert "Traceback" not in err
