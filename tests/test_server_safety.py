"""The stop path under attack (issue 9): robots that hang, raise or leak a
cancellation; floods of pending commands; submitters that give up.  Each test is
one promise, run on the virtual-time loop (``conftest.py``), so the times asserted
are the loop's exact times, not the wall clock's."""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable

import pytest
from pydantic import ValidationError

from commanding_sensors import (
    Command,
    CommandName,
    CommandOutOfLimits,
    Decision,
    Motion,
    Notice,
    Outcome,
    RobotError,
    RobotLimits,
    Server,
    ServerStopped,
    Subscription,
    Verdict,
    clock,
)
from commanding_sensors.testing import RecordingRobot


def now() -> float:
    return asyncio.get_running_loop().time()


def server_tasks() -> list[str]:
    return [t.get_name() for t in asyncio.all_tasks() if t.get_name().startswith("server-")]


async def test_these_tests_run_in_virtual_time() -> None:
    assert clock.is_virtual()


# ---------------------------------------------------------------- emergency stop first


@pytest.mark.parametrize("pending", [0, 1_000, 100_000])
async def test_an_emergency_exit_calls_stop_before_anything_else(
    pending: int, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    robot = RecordingRobot()
    seen: dict[str, int] = {}
    async with Server(robot) as server, server.records() as stream:
        nav = server.connect("nav", priority=9)
        futures = [nav.submit_nowait(Command.go_forward(0.2)) for _ in range(pending)]
        logged_before = len(caplog.records)

        def at_stop() -> None:
            seen["answered"] = sum(f.done() for f in futures)
            seen["logged"] = len(caplog.records) - logged_before
            seen["published"] = len(stream._queue)

        robot.on_stop = at_stop
        published_before = len(stream._queue)
        await server.emergency_exit("bumpers").trigger("hit")
        assert robot.stops == 1
        assert seen == {"answered": 0, "logged": 0, "published": published_before}
        verdicts = [f.result() for f in futures]  # all answered once the stop is done
    assert all(v.outcome is Outcome.REFUSED and "bumpers" in v.reason for v in verdicts)
    assert robot.executed_count == 0


async def test_pending_commands_wait_while_the_emergency_stop_is_on_its_way() -> None:
    """The flag goes up before the stop is called: a stop that takes a while cannot
    let a motion command through to restart the robot."""
    robot = RecordingRobot()
    robot.stop_delay = 0.2
    async with Server(robot) as server:
        nav = server.connect("nav", priority=9)
        trigger = asyncio.create_task(server.emergency_exit("panic").trigger())
        await asyncio.sleep(0.05)  # the stop is in flight
        during = await nav.submit(Command.go_forward(0.3))
        await trigger
    assert during.outcome is Outcome.REFUSED
    assert robot.executed_count == 0


async def test_a_trigger_returns_in_bounded_time_when_stop_hangs() -> None:
    robot = RecordingRobot()
    async with Server(robot, stop_timeout=0.25) as server, server.records() as stream:
        robot.stop_delay = math.inf
        start = now()
        with pytest.raises(RobotError, match="did not take the stop"):
            await server.emergency_exit("bumpers").trigger("hit")
        assert now() - start == pytest.approx(0.25)
        assert server.emergency  # still engaged: motion stays refused
        robot.stop_delay = 0.0
    events = [r.event async for r in stream if isinstance(r, Notice)]
    assert "stop-failed" in events


# ---------------------------------------------------------------- a robot cannot take it down


async def test_execute_leaking_a_cancellation_fails_that_command_and_the_server_goes_on() -> None:
    robot = RecordingRobot(
        fail_on=lambda c: c.name == "GO-BKWD", raises=lambda _: asyncio.CancelledError()
    )
    async with Server(robot) as server:
        nav = server.connect("nav")
        bad = await nav.submit(Command.go_backward(0.2))
        assert server.running
        after = await asyncio.wait_for(nav.submit(Command.go_forward(0.2)), 5.0)
    assert bad.outcome is Outcome.FAILED
    assert "CancelledError of its own" in bad.reason  # a true reason, not "stopped"
    assert after.outcome is Outcome.ACCEPTED
    assert robot.motion is Motion.STOPPED


async def test_an_execute_that_needs_its_task_runs_in_the_arbiters() -> None:
    """The server enters execute in the arbiter task's own step, so a robot may
    use what needs a current task (asyncio.timeout), whether it waits or not."""

    class TimeoutRobot(RecordingRobot):
        async def execute(self, command: Command) -> None:
            async with asyncio.timeout(1.0):  # RuntimeError outside a task
                if command.name is CommandName.GO_BKWD:
                    await asyncio.sleep(0.01)
            await super().execute(command)

    robot = TimeoutRobot()
    async with Server(robot) as server:
        nav = server.connect("nav")
        quick = await nav.submit(Command.go_forward(0.2))
        slow = await nav.submit(Command.go_backward(0.2))
    assert quick.outcome is slow.outcome is Outcome.ACCEPTED, (quick.reason, slow.reason)
    assert robot.executed == [Command.go_forward(0.2), Command.go_backward(0.2)]


async def test_an_execute_that_hangs_fails_after_execute_timeout_and_the_robot_stops() -> None:
    robot = RecordingRobot(delay=math.inf)
    async with Server(robot, execute_timeout=0.5, deadman=None) as server:
        nav = server.connect("nav")
        start = now()
        hung = await nav.submit(Command.go_forward(0.2))
        assert now() - start == pytest.approx(0.5)
        robot.delay = 0.0
        after = await nav.submit(Command.stop())
    assert hung.outcome is Outcome.FAILED and "within 0.5 s" in hung.reason
    assert robot.stops >= 1
    assert after.outcome is Outcome.ACCEPTED


async def test_a_cancelled_entry_leaves_nothing_running() -> None:
    robot = RecordingRobot()
    robot.read_delay = math.inf
    server = Server(robot, read_timeout=10.0)
    with pytest.raises(TimeoutError):
        async with asyncio.timeout(0.1):
            await server.__aenter__()
    assert not server.running
    assert server_tasks() == []
    with pytest.raises(ServerStopped):
        server.connect("late").submit_nowait(Command.go_forward(0.2))
    assert robot.executed_count == 0


async def test_a_first_read_that_hangs_is_bounded_and_the_server_starts() -> None:
    robot = RecordingRobot()
    robot.read_delay = math.inf
    async with Server(robot, read_timeout=0.2) as server:
        assert server.state is None  # it could not say
        assert (await server.connect("a").submit(Command.stop())).outcome is Outcome.ACCEPTED


async def test_leaving_takes_bounded_time_when_stop_hangs_and_says_so(
    caplog: pytest.LogCaptureFixture,
) -> None:
    robot = RecordingRobot()
    start = 0.0
    with pytest.raises(RobotError, match="did not take the stop"):
        async with Server(robot, stop_timeout=0.3) as server:
            stream = server.subscribe()
            robot.stop_delay = math.inf
            start = now()
    assert now() - start == pytest.approx(0.3)
    assert server_tasks() == []
    assert "robot.stop() failed" in caplog.text
    assert [r async for r in stream]  # the subscription ended, it did not hang


async def test_subscriptions_end_even_when_the_final_stop_raises() -> None:
    robot = RecordingRobot()
    records: list[object] = []

    async def read(stream: Subscription) -> None:
        async for record in stream:
            records.append(record)

    with pytest.raises(RobotError):
        async with Server(robot) as server:
            reader = asyncio.create_task(read(server.subscribe()))
            await server.connect("a").submit(Command.go_forward(0.2))
            robot.stop_fails = True
    await asyncio.wait_for(reader, 5.0)  # it ended
    assert isinstance(records[-1], Notice) and records[-1].event == "stop"


async def test_the_deadman_stops_a_robot_whose_execute_hangs() -> None:
    robot = RecordingRobot()
    async with Server(robot, deadman=0.5, execute_timeout=60.0) as server:
        nav = server.connect("nav")
        await nav.submit(Command.go_forward(0.3))
        robot.delay = math.inf  # the next execute never returns
        hung = nav.submit_nowait(Command.go_forward(0.4))
        await asyncio.sleep(0.6)
        assert not hung.done()
        assert robot.motion is Motion.STOPPED  # the deadman did not wait for it
        robot.delay = 0.0
    assert (await hung).outcome is Outcome.FAILED


async def test_the_deadman_stops_a_robot_that_cannot_say_whether_it_moves() -> None:
    robot = RecordingRobot()
    async with Server(robot, deadman=0.5, read_timeout=0.2) as server:
        await server.connect("nav").submit(Command.go_forward(0.3))
        robot.read_delay = math.inf
        await asyncio.sleep(0.8)
        assert robot.motion is Motion.STOPPED
        robot.read_delay = 0.0


async def test_the_deadman_tries_again_until_the_stop_works() -> None:
    robot = RecordingRobot()
    async with Server(robot, deadman=0.5) as server:
        await server.connect("nav").submit(Command.go_forward(0.3))
        robot.stop_fails = True
        await asyncio.sleep(2.0)
        assert robot.moving
        robot.stop_fails = False
        await asyncio.sleep(1.0)
        assert robot.motion is Motion.STOPPED


# ---------------------------------------------------------------- nothing lost, nothing twice


async def test_a_submitter_that_gives_up_withdraws_its_command() -> None:
    robot = RecordingRobot(delay=0.5)
    async with Server(robot) as server, server.records() as stream:
        a, b = server.connect("a", priority=1), server.connect("b", priority=2)
        busy = a.submit_nowait(Command.go_forward(0.2))
        await asyncio.sleep(0.1)  # a's command is executing; b's waits for the next decision
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(b.submit(Command.turn_left(30.0)), 0.1)
        assert (await busy).outcome is Outcome.ACCEPTED
        await a.submit(Command.stop())
    verdicts = [r async for r in stream if isinstance(r, Verdict)]
    withdrawn = [v for v in verdicts if v.client == "b"]
    assert [v.outcome for v in withdrawn] == [Outcome.WITHDRAWN]
    assert all(c.name != "TURN-LEFT" for c in robot.executed)
    assert len(verdicts) == 3 and len({v.id for v in verdicts}) == 3


async def test_a_cancelled_future_of_submit_nowait_is_withdrawn_too() -> None:
    robot = RecordingRobot(delay=0.5)
    async with Server(robot) as server:
        a, b = server.connect("a", priority=1), server.connect("b", priority=2)
        a.submit_nowait(Command.go_forward(0.2))
        await asyncio.sleep(0.1)
        future = b.submit_nowait(Command.turn_left(30.0))
        future.cancel()
        await asyncio.sleep(0)
        assert server.pending_count == 0
    assert server.verdict_counts[Outcome.WITHDRAWN] == 1
    assert all(c.name != "TURN-LEFT" for c in robot.executed)


async def test_a_hundred_thousand_pending_commands_each_get_one_verdict() -> None:
    robot = RecordingRobot()
    async with Server(robot) as server:
        clients = [server.connect(f"c{i}", priority=1 + i % 10) for i in range(10)]
        futures = [c.submit_nowait(Command.go_forward(0.2)) for c in clients for _ in range(10**4)]
        verdicts = await asyncio.gather(*futures)
    assert len({v.id for v in verdicts}) == 10**5
    assert sum(v.outcome is Outcome.ACCEPTED for v in verdicts) == robot.executed_count
    assert sum(server.verdict_counts.values()) == 10**5


async def test_history_is_bounded_in_bytes_not_only_in_decisions() -> None:
    robot = RecordingRobot()
    async with Server(robot, history_size=5, decision_keep=8) as server:
        clients = [server.connect(f"c{i}", priority=1 + i % 10) for i in range(20)]
        for _ in range(10):
            futures = [c.submit_nowait(Command.go_forward(0.2)) for c in clients for _ in range(50)]
            await asyncio.gather(*futures)
        history = server.history
    assert len(history) == 5
    for decision in history:
        assert isinstance(decision, Decision)
        assert len(decision.losers) <= 8 and len(decision.expired) <= 8
        assert len(decision.refused) <= 8
        assert decision.winner is not None
        assert len(decision.losers) + decision.omitted == 999


# ---------------------------------------------------------------- bad input at the door


@pytest.mark.parametrize("value", ["0.3", True, b"1"])
def test_a_number_must_be_a_number(value: object) -> None:
    with pytest.raises(ValidationError, match=r"speed[\s\S]*valid number"):
        Command.go_forward(value)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("command", "field", "value"),
    [
        (lambda: Command.go_forward(1e308), "speed", "1e+308"),
        (lambda: Command.go_backward(1.5), "speed", "1.5"),
        (lambda: Command.velocity(0.2, -9.0), "angular", "-9.0"),
        (lambda: Command.velocity(-2.0, 0.0), "linear", "-2.0"),
        (lambda: Command.turn_left(1e-7), "angle", "1e-07"),
    ],
)
async def test_what_the_robot_cannot_do_is_refused_at_submit(
    command: Callable[[], Command], field: str, value: str
) -> None:
    robot = RecordingRobot(limits=RobotLimits(max_speed=1.0, max_angular=1.5, min_turn=0.01))
    async with Server(robot) as server:
        client = server.connect("a")
        with pytest.raises(CommandOutOfLimits) as caught:
            client.submit_nowait(command())
        assert server.pending_count == 0
    message = str(caught.value)
    assert f"{field} = {value}" in message and "this robot takes" in message
    assert robot.executed_count == 0


@pytest.mark.parametrize("executed", [False, True])
def test_a_trusted_verdict_is_the_validated_verdict(executed: bool) -> None:
    from commanding_sensors.commands import Submission
    from commanding_sensors.server import trusted

    command = Command.turn_left(30.0)
    winner = Submission(id=3, client="avoid", client_id=1, priority=1, command=command)
    values: dict[str, object] = {
        "kind": "verdict",
        "id": 7,
        "client": "nav",
        "client_id": 2,
        "priority": 9,
        "command": Command.go_forward(0.3),
        "outcome": Outcome.REJECTED if executed else Outcome.REFUSED,
        "executed": winner if executed else None,
        "decision": 4 if executed else None,
        "submitted_at": 1.25,
        "decided_at": 1.5,
        "reason": "lost to TURN-LEFT from 1" if executed else "locked at priority 3",
    }
    made, validated = trusted(Verdict, dict(values)), Verdict(**values)
    assert made == validated
    assert made.model_dump_json() == validated.model_dump_json()
    assert made.model_fields_set == validated.model_fields_set
    assert Verdict.model_validate_json(made.model_dump_json()) == validated
    assert made.model_copy(update={"reason": "x"}).reason == "x"
    submission = trusted(Submission, winner.model_dump() | {"command": command})
    assert submission == winner and submission.model_dump_json() == winner.model_dump_json()
    with pytest.raises(AssertionError, match="exactly"):
        trusted(Verdict, {"id": 1})


async def test_the_hot_paths_records_are_the_validated_records() -> None:
    """The verdicts and submissions the server builds from literals (no validation
    on the hot path) equal the validated records, field sets and JSON included."""
    async with Server(RecordingRobot(), deadman=None) as server:
        avoid = server.connect("avoid", priority=1, max_speed=0.2, clamp=True)
        nav = server.connect("nav", priority=9)
        won, lost = await asyncio.gather(
            avoid.submit(Command.go_forward(0.5)), nav.submit(Command.go_forward(0.3))
        )
    for verdict in (won, lost):
        validated = Verdict.model_validate(verdict.model_dump())
        assert verdict == validated
        assert verdict.model_dump_json() == validated.model_dump_json()
        assert verdict.model_fields_set == set(Verdict.model_fields)
        assert verdict.executed is not None
        assert verdict.executed.model_fields_set == set(type(verdict.executed).model_fields)
    assert won.clamped and not lost.clamped
