"""Exactly once through real parts: the driver, the fault relay and the emulator on
real pseudo-terminals, attacked as in issue 9; and the wire's limits.

The million-request argument is in ``test_serial_session.py`` (the sans-I/O core);
here a hypothesis-chosen fault schedule goes through the real relay, with reads
overlapping commands so that retries and reconnections interleave.  Every verdict
must be truthful (``test_serial_faults.check_truthful``).  Nothing asserts on time:
waits are bounded only so that a broken build fails instead of hanging.
"""

from __future__ import annotations

import asyncio
import logging

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_serial import FAST, Held, eventually, real_time
from test_serial_faults import DRIVER, LoggingRobot, check_truthful, execute

from commanding_sensors import Command, CommandOutOfLimits, RobotError, Server
from commanding_sensors.robot import LinkState, RobotLimits
from commanding_sensors.serial.codec import Codec
from commanding_sensors.serial.driver import SerialRobot
from commanding_sensors.serial.emulator import Emulator, serve
from commanding_sensors.serial.framing import WireFrame, encode_frame
from commanding_sensors.serial.messages import WIRE_MAX, WIRE_MIN_TURN, Execute
from commanding_sensors.serial.relay import Faults, FaultyRelay
from commanding_sensors.testing import RecordingRobot


@real_time
async def test_a_retry_across_a_reconnection_is_not_executed_again() -> None:
    """Issue 9, attack 1: two requests in flight, every reply lost; the older gives
    up, the link goes down and comes back with ``HELLO``.  The younger is not sent
    again across the ``HELLO``: it fails, and if the robot took it, the ``HELLO``
    stopped the robot after it.  A turn never turns twice."""
    robot = LoggingRobot()
    turn = Command.turn_left(30.0)
    async with (
        serve(robot, watchdog=None) as served,
        FaultyRelay(served.path) as relay,
        SerialRobot(relay.path, **DRIVER | {"keepalive": None}) as driver,
    ):
        relay.to_host = Faults(drop=1.0)
        older = asyncio.ensure_future(driver.read_state())
        younger = asyncio.ensure_future(driver.execute(turn))
        await eventually(lambda: driver.link is not LinkState.UP)
        relay.to_host = Faults()
        outcomes = await asyncio.gather(older, younger, return_exceptions=True)
        async with asyncio.timeout(10):
            await driver.wait_for(LinkState.UP)
        await driver.execute(Command.go_forward(0.1))  # the link works again
        assert served.emulator.stats.too_old == 0
    assert isinstance(outcomes[1], RobotError), "an unacknowledged turn was reported accepted"
    assert robot.log.count(turn) <= 1
    check_truthful(robot, [Command.go_forward(0.1)], [turn])


@real_time
async def test_a_link_lost_mid_request_fails_the_request_at_once() -> None:
    """The port goes away while a command is being carried out: the call raises
    at once, from the link loss, without waiting for its attempts to run out."""
    robot = Held()
    driver = SerialRobot("unset", **FAST | {"retries": 1000})
    async with serve(robot) as served:
        driver.url = served.path
        await driver.__aenter__()
        going = asyncio.ensure_future(driver.execute(Command.go_forward(0.3)))
        await eventually(lambda: robot.executing)
    # Leaving the block closed the emulator's pty: the driver's port failed.
    with pytest.raises(RobotError, match="link lost before a reply"):
        await going
    assert driver.link is not LinkState.UP
    await driver.aclose()


async def soak(steps: list[tuple[Faults, int]], seed: int) -> None:
    robot = LoggingRobot()
    accepted: list[Command] = []
    failed: list[Command] = []
    count = 0
    async with (
        serve(robot, watchdog=0.5) as served,
        FaultyRelay(served.path, seed=seed) as relay,
        SerialRobot(relay.path, **DRIVER) as driver,
    ):

        async def reads(stop: asyncio.Event) -> None:
            while not stop.is_set():
                try:
                    await driver.read_bumpers()
                except RobotError:
                    await asyncio.sleep(0.01)

        for faults, commands in steps:
            relay.faults = faults
            stop = asyncio.Event()
            async with asyncio.TaskGroup() as group:
                group.create_task(reads(stop))
                for _ in range(commands):
                    count += 1
                    await execute(
                        driver, Command.turn_left(round(0.01 * count, 2)), accepted, failed
                    )
                stop.set()
        relay.faults = Faults()
        relay.restore()
        async with asyncio.timeout(10):
            await driver.wait_for(LinkState.UP)
        await driver.stop()
    check_truthful(robot, accepted, failed)
    assert len(accepted) + len(failed) == count


fault_steps = st.lists(
    st.tuples(
        st.builds(
            Faults,
            corrupt=st.sampled_from([0.0, 0.01, 0.03]),
            drop=st.sampled_from([0.0, 0.01, 0.03]),
            delay=st.sampled_from([0.0, 0.005]),
            delay_time=st.sampled_from([0.05, 0.15]),
            cut=st.sampled_from([0.0, 0.002]),
            cut_time=st.just(0.2),
        ),
        st.integers(1, 8),
    ),
    min_size=1,
    max_size=4,
)


@settings(
    max_examples=10,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(fault_steps, st.integers(0, 1000))
def test_any_fault_schedule_through_the_relay_is_truthful(
    steps: list[tuple[Faults, int]], seed: int
) -> None:
    """1 % drop + 1 % corrupt + delays and cuts, as hypothesis schedules them,
    with reads beside the commands: no command twice, no verdict a lie."""
    asyncio.run(asyncio.wait_for(soak(steps, seed), 60))


# ---- the wire's limits ----------------------------------------------------------


def test_the_drivers_limits_never_exceed_the_wire() -> None:
    driver = SerialRobot(
        "loop://",
        limits=RobotLimits(max_speed=1e300, max_angular=1e300, min_turn=1e-12, max_turn=1e9),
    )
    assert driver.limits.max_speed == driver.limits.max_angular == WIRE_MAX
    assert (driver.limits.min_turn, driver.limits.max_turn) == (WIRE_MIN_TURN, WIRE_MAX)
    assert SerialRobot("loop://").limits == RobotLimits()  # the LABMATE's fit already
    for too_much in (
        Command.go_forward(1e308),
        Command.velocity(0.0, WIRE_MAX * 2),
        Command.turn_left(1e-7),
    ):
        with pytest.raises(CommandOutOfLimits):
            driver.limits.check(too_much)


@real_time
async def test_the_server_refuses_at_submit_what_the_wire_cannot_carry() -> None:
    async with (
        serve(RecordingRobot()) as served,
        SerialRobot(served.path, limits=RobotLimits(max_speed=1e300), **FAST) as driver,
        Server(driver) as server,
    ):
        client = server.connect("navigator", priority=5)
        with pytest.raises(CommandOutOfLimits, match="speed = 1e"):
            await client.submit(Command.go_forward(1e308))
        # Past the server, the driver refuses it too, naming the field and the value.
        with pytest.raises(RobotError, match=r"GO-FRWD cannot be sent: speed = 1e\+308"):
            await driver.execute(Command.go_forward(1e308))
        with pytest.raises(RobotError, match="angle = 1e-07 degrees is below"):
            await driver.execute(Command.turn_left(1e-7))
        await driver.execute(Command.go_forward(0.2))  # nothing was sent for them


@pytest.mark.parametrize(
    ("command", "says"),
    [
        (Command.go_forward(1e308), "speed = 1e+308"),
        (Command.go_backward(2200.0), "speed = 2200.0"),
        (Command.velocity(-1e20, 0.0), "linear = -1e+20"),
        (Command.velocity(0.0, 3e3), "angular = 3000.0"),
        (Command.turn_right(1e-7), "angle = 1e-07"),
    ],
)
def test_encoding_a_value_beyond_the_wire_names_it(command: Command, says: str) -> None:
    with pytest.raises(ValueError) as raised:
        Codec().encode(1, Execute(command))
    assert type(raised.value) is ValueError and says in str(raised.value)


# ---- repeated warnings ----------------------------------------------------------


def test_a_flood_of_garbage_costs_a_few_warnings(caplog: pytest.LogCaptureFixture) -> None:
    """Issue 9, attack 18: garbage frames into the emulator.  Every one is counted;
    a warning is logged for the 1st, 10th, 100th... of each kind."""
    emulator = Emulator(RecordingRobot(), watchdog=None)
    good = encode_frame(WireFrame(0x12, 1, b"\x00\x00\x00\x01"))
    bad = bytearray(good)
    bad[-1] ^= 0xFF  # a CRC error
    garbage = bytes(bad) * 20_000 + encode_frame(WireFrame(0x12, 2, b"\x00")) * 5_000

    async def feed() -> None:
        emulator.feed(garbage)

    with caplog.at_level(logging.DEBUG):
        asyncio.run(feed())
    stats = emulator.codec.stats
    assert stats.checksum_errors == 20_000 and emulator.codec.malformed == 5_000
    warnings = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warnings) == 5 + 4  # 1, 10, 100, 1000, 10000; 1, 10, 100, 1000
    assert "(checksum_errors: 10000 so far)" in warnings[4].getMessage()


# ---- bounded memory ---------------------------------------------------------------


def test_a_long_session_runs_in_bounded_memory() -> None:
    """Issue 9, attack 9: a driver and the emulator serving the simulator as the
    command line does (bounded telemetry), many reads and a few commands: after
    warm-up, what is allocated and kept does not grow with the requests."""
    import gc
    import tracemalloc

    from test_emulator import simulator

    serving, robot = simulator("--experiment", "experiment1")

    async def session(rounds: int, driver: SerialRobot) -> None:
        for i in range(rounds):
            if i % 50 == 0:
                await driver.execute(Command.turn_left(1.0 + i % 7))
            await (driver.read_bumpers() if i % 2 else driver.read_state())

    async def long_session() -> tuple[int, int]:
        async with (
            robot,
            serve(robot, on_session=serving.on_session) as served,
            SerialRobot(served.path, keepalive=None, **FAST) as driver,
        ):
            # Traced from the start: what the warm-up allocated and the session later
            # frees (the telemetry's oldest records) must be seen being freed.
            tracemalloc.start()
            try:
                await session(1500, driver)  # warm-up: the telemetry fills up to its limit
                gc.collect()
                before = tracemalloc.get_traced_memory()[0]
                await session(5000, driver)
                gc.collect()
                grown = tracemalloc.get_traced_memory()[0] - before
            finally:
                tracemalloc.stop()
            assert served.emulator.sessions.remembered <= 5000 // 50
            return grown, served.emulator.stats.requests

    grown, requests = asyncio.run(asyncio.wait_for(long_session(), 300))
    assert requests > 6000
    assert grown < 64_000, f"{grown} bytes more after 5,000 requests"
