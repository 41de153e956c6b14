"""The server's rules (issue 2), one behaviour per test, against a real server and
the RecordingRobot (a real, tiny low-level controller, not a mock of the server)."""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable

import pytest
from pydantic import ValidationError

from commanding_sensors import (
    Client,
    ClientDisconnected,
    Command,
    CommandName,
    Decision,
    Motion,
    Notice,
    Outcome,
    Server,
    ServerStopped,
    UnknownClient,
    Verdict,
    clock,
)
from commanding_sensors.server import ServerConfig
from commanding_sensors.testing import RecordingRobot


async def test_single_command_is_accepted_and_executed() -> None:
    robot = RecordingRobot()
    async with Server(robot) as server:
        nav = server.connect("navigator", priority=9)
        verdict = await nav.submit(Command.go_forward(speed=0.3))
    assert verdict.outcome is Outcome.ACCEPTED
    assert verdict.executed is not None and verdict.executed.id == verdict.id
    assert verdict.client == "navigator" and verdict.client_id == 1 and verdict.priority == 9
    assert robot.executed == [Command.go_forward(speed=0.3)]


async def test_highest_priority_wins_and_losers_hear_what_was_executed() -> None:
    robot = RecordingRobot()
    async with Server(robot) as server:
        avoid = server.connect("Collision Avoidance", priority=1)
        nav = server.connect("Simple Navigation", priority=9)
        turn = Command.turn_left(20)
        lost, won = await asyncio.gather(nav.submit(Command.go_forward(0.3)), avoid.submit(turn))
    assert won.outcome is Outcome.ACCEPTED
    assert lost.outcome is Outcome.REJECTED
    assert lost.executed is not None
    assert (lost.executed.client, lost.executed.priority, lost.executed.command) == (
        "Collision Avoidance",
        1,
        turn,
    )
    assert lost.decision == won.decision
    assert robot.executed == [turn]


async def test_rejected_commands_are_cleared_not_executed_later() -> None:
    robot = RecordingRobot(delay=0.01)
    async with Server(robot) as server:
        clients = [server.connect(f"c{i}", priority=i + 1) for i in range(5)]
        verdicts = await asyncio.gather(
            *(c.submit(Command.go_forward(0.1 * (i + 1))) for i, c in enumerate(clients))
        )
        await asyncio.sleep(0.05)  # time for any (wrong) later execution
    assert [v.outcome for v in verdicts] == [Outcome.ACCEPTED] + [Outcome.REJECTED] * 4
    assert robot.executed == [Command.go_forward(0.1)]


async def test_commands_arriving_during_an_execute_are_decided_next() -> None:
    robot = RecordingRobot(delay=0.02)
    async with Server(robot) as server:
        a, b = server.connect("a", priority=5), server.connect("b", priority=6)
        first = a.submit_nowait(Command.go_forward(0.2))
        await asyncio.sleep(0.005)  # a's command is executing now
        second = b.submit_nowait(Command.go_backward(0.2))
        v1, v2 = await first, await second
    assert v1.outcome is v2.outcome is Outcome.ACCEPTED
    assert v1.decision != v2.decision


def _winners_for(seed: int) -> list[str]:
    async def body() -> list[str]:
        async with Server(RecordingRobot(), seed=seed) as server:
            clients = [server.connect(f"c{i}", priority=4) for i in range(4)]
            winners = []
            for _ in range(20):
                verdicts = await asyncio.gather(*(c.submit(Command.stop()) for c in clients))
                winners += [v.client for v in verdicts if v.outcome is Outcome.ACCEPTED]
            return winners

    return clock.run(body())


def test_ties_are_broken_arbitrarily_but_reproducibly() -> None:
    first, again, other = _winners_for(7), _winners_for(7), _winners_for(8)
    assert len(first) == 20
    assert first == again
    assert first != other
    assert len(set(first)) > 1  # arbitrary, not always the first to submit


async def test_client_submitting_in_reaction_to_one_event_are_decided_together() -> None:
    """Clients woken by one event (here: one asyncio.Event) land in one decision."""
    robot = RecordingRobot()
    async with Server(robot) as server:
        event = asyncio.Event()
        verdicts: list[Verdict] = []

        async def react(client_name: str, priority: int) -> None:
            client = server.connect(client_name, priority=priority)
            await event.wait()
            verdicts.append(await client.submit(Command.go_forward(0.1 * priority)))

        async with asyncio.TaskGroup() as tg:
            for i in range(1, 9):
                tg.create_task(react(f"c{i}", 11 - i))
            await asyncio.sleep(0)
            event.set()
    assert len({v.decision for v in verdicts}) == 1
    assert [v.client for v in verdicts if v.outcome is Outcome.ACCEPTED] == ["c8"]


async def test_the_commands_of_one_turn_are_decided_together_in_the_next() -> None:
    """By default (settle_turns 0) a decision takes every command submitted in the
    turn of the loop before it; one submitted a turn later is the next decision's."""
    robot = RecordingRobot()
    async with Server(robot) as server:
        a, b, c = (server.connect(n, priority=p) for n, p in (("a", 5), ("b", 3), ("c", 1)))
        first = [a.submit_nowait(Command.go_forward(0.1)), b.submit_nowait(Command.stop())]
        await asyncio.sleep(0)  # the arbiter decides a's and b's in this turn
        late = c.submit_nowait(Command.turn_left(10))
        lost, won, alone = await first[0], await first[1], await late
    assert lost.decision == won.decision != alone.decision
    assert (lost.outcome, won.outcome, alone.outcome) == (
        Outcome.REJECTED,
        Outcome.ACCEPTED,
        Outcome.ACCEPTED,
    )


async def test_settle_turns_waits_for_a_quiet_turn() -> None:
    """With settle_turns 1 a command submitted in the turn after the first still
    lands in the same decision."""
    robot = RecordingRobot()
    async with Server(robot, settle_turns=1) as server:
        a, c = server.connect("a", priority=5), server.connect("c", priority=1)
        early = a.submit_nowait(Command.go_forward(0.1))
        await asyncio.sleep(0)
        late = c.submit_nowait(Command.turn_left(10))
        lost, won = await early, await late
    assert lost.decision == won.decision
    assert (lost.outcome, won.outcome) == (Outcome.REJECTED, Outcome.ACCEPTED)


async def test_a_hold_keeps_slow_reactions_in_the_same_decision() -> None:
    robot = RecordingRobot()
    async with Server(robot) as server:
        fast, slow = server.connect("fast", priority=5), server.connect("slow", priority=2)
        hold = server.hold()
        v_fast = fast.submit_nowait(Command.go_forward(0.3))
        for _ in range(10):  # the slow client takes ten turns of the loop to react
            await asyncio.sleep(0)
        v_slow = slow.submit_nowait(Command.turn_right(10))
        hold.release()
        fast_verdict, slow_verdict = await v_fast, await v_slow
    assert fast_verdict.decision == slow_verdict.decision
    assert slow_verdict.outcome is Outcome.ACCEPTED
    assert fast_verdict.outcome is Outcome.REJECTED


def test_expired_commands_are_not_executed() -> None:
    async def body() -> tuple[Verdict, Verdict, RecordingRobot]:
        robot = RecordingRobot(delay=1.0)
        async with Server(robot, deadman=None) as server:
            a, b = server.connect("a", priority=1), server.connect("b", priority=2)
            first = a.submit_nowait(Command.go_forward(0.3))
            await asyncio.sleep(0.1)  # 'first' is executing for a second
            late = b.submit_nowait(Command.turn_left(10, ttl=0.5))
            return await first, await late, robot

    first, late, robot = clock.run(body())
    assert first.outcome is Outcome.ACCEPTED
    assert late.outcome is Outcome.EXPIRED and late.executed is None
    assert robot.executed == [Command.go_forward(0.3)]


async def test_lock_refuses_lower_priorities_until_released() -> None:
    robot = RecordingRobot()
    async with Server(robot) as server:
        high, low = server.connect("high", priority=2), server.connect("low", priority=7)
        lock = server.lock(3, owner="supervisor")
        refused = await low.submit(Command.go_forward(0.2))
        allowed = await high.submit(Command.go_forward(0.2))
        lock.release()
        after = await low.submit(Command.go_backward(0.2))
    assert refused.outcome is Outcome.REFUSED and "locked at priority 3" in refused.reason
    assert allowed.outcome is Outcome.ACCEPTED
    assert after.outcome is Outcome.ACCEPTED


async def test_engaging_a_lock_refuses_what_is_pending_below_it() -> None:
    robot = RecordingRobot(delay=0.02)
    async with Server(robot) as server:
        a, b = server.connect("a", priority=1), server.connect("b", priority=8)
        busy = a.submit_nowait(Command.go_forward(0.2))
        await asyncio.sleep(0.005)
        waiting = b.submit_nowait(Command.go_backward(0.2))
        server.lock(4)
        assert waiting.done()  # answered at once, not at the next decision
        assert (await waiting).outcome is Outcome.REFUSED
        assert (await busy).outcome is Outcome.ACCEPTED


async def test_emergency_exit_stops_at_once_even_during_a_slow_execute() -> None:
    robot = RecordingRobot(delay=0.05)
    async with Server(robot) as server:
        nav = server.connect("nav", priority=9)
        going = nav.submit_nowait(Command.go_forward(0.3))
        await asyncio.sleep(0.01)
        assert robot.executing
        exit = server.emergency_exit("bumpers")
        await exit.trigger("bumper hit")
        assert robot.stops_while_executing == 1  # it did not wait for the execute
        verdict = await going
        assert verdict.outcome is Outcome.ACCEPTED
        assert "emergency" in verdict.reason
        assert robot.motion is Motion.STOPPED  # the late GO-FRWD did not restart motion
        refused = await nav.submit(Command.go_forward(0.3))
        stop = await nav.submit(Command.stop())
        exit.release()
        resumed = await nav.submit(Command.go_forward(0.3))
    assert refused.outcome is Outcome.REFUSED and "bumpers" in refused.reason
    assert stop.outcome is Outcome.ACCEPTED  # stopping is never refused by an exit
    assert resumed.outcome is Outcome.ACCEPTED


async def test_emergency_exit_works_under_a_flood_of_commands() -> None:
    robot = RecordingRobot(turns=1)
    async with Server(robot) as server:
        clients = [server.connect(f"c{i}", priority=1 + i % 10) for i in range(50)]
        futures = [c.submit_nowait(Command.go_forward(0.2)) for c in clients for _ in range(20)]
        await server.emergency_exit("panic").trigger("flood")
        assert robot.stops == 1
        executed_before = robot.executed_count
        verdicts = await asyncio.gather(*futures)
        assert robot.executed_count == executed_before  # nothing ran after the trigger
    assert all(v.outcome in (Outcome.REFUSED, Outcome.ACCEPTED) for v in verdicts)
    assert sum(v.outcome is Outcome.REFUSED for v in verdicts) >= 999


def test_deadman_stops_a_robot_left_moving() -> None:
    async def body() -> tuple[RecordingRobot, list[Notice]]:
        robot = RecordingRobot()
        async with Server(robot, deadman=0.5, idle_after=0.2) as server, server.records() as stream:
            nav = server.connect("nav", priority=9)
            await nav.submit(Command.go_forward(0.3))
            assert robot.moving
            await asyncio.sleep(0.3)
            assert server.active_client is None  # idle after 0.2 s
            assert robot.moving  # but not stopped yet
            await asyncio.sleep(0.3)
            assert not robot.moving
            stops = robot.stops
        notices = []
        async for record in stream:
            if isinstance(record, Notice):
                notices.append(record)
        assert stops == 1
        return robot, notices

    _, notices = clock.run(body())
    events = [n.event for n in notices]
    assert events.index("control") < events.index("idle") < events.index("deadman")


def test_deadman_leaves_a_commanded_robot_alone() -> None:
    async def body() -> int:
        robot = RecordingRobot()
        async with Server(robot, deadman=0.5) as server:
            nav = server.connect("nav", priority=9)
            for _ in range(20):
                await nav.submit(Command.go_forward(0.3))
                await asyncio.sleep(0.2)
            return robot.stops

    assert clock.run(body()) == 0


async def test_control_is_announced_with_its_start_time() -> None:
    async with Server(RecordingRobot()) as server:
        assert server.active_client is None
        a = server.connect("a", priority=3)
        verdict = await a.submit(Command.go_forward(0.1))
        control = server.control
        assert control is not None and control.client == "a"
        assert control.since >= verdict.submitted_at


async def test_history_is_bounded_and_keeps_winner_and_losers() -> None:
    async with Server(RecordingRobot(), history_size=5) as server:
        a, b = server.connect("a", priority=1), server.connect("b", priority=2)
        for _ in range(8):
            await asyncio.gather(a.submit(Command.stop()), b.submit(Command.stop()))
        history = server.history
    assert len(history) == 5
    assert [d.id for d in history] == [4, 5, 6, 7, 8]
    for decision in history:
        assert decision.winner is not None and decision.winner.client == "a"
        assert [s.client for s in decision.losers] == ["b"]
        assert decision.outcome is Outcome.ACCEPTED


async def test_subscription_streams_verdicts_then_their_decision() -> None:
    async with Server(RecordingRobot()) as server:
        stream = server.subscribe()
        a, b = server.connect("a", priority=1), server.connect("b", priority=2)
        await asyncio.gather(a.submit(Command.reset()), b.submit(Command.reset()))
    records = [r async for r in stream]
    kinds = [r.kind for r in records if not isinstance(r, Notice)]
    assert kinds == ["verdict", "verdict", "decision"]
    decision = next(r for r in records if isinstance(r, Decision))
    assert decision.winner is not None and decision.winner.client == "a"
    # Every record is a pydantic model that survives a JSON round trip.
    for record in records:
        assert type(record).model_validate_json(record.model_dump_json()) == record


async def test_verdicts_are_logged_in_the_papers_style(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="commanding_sensors.server")
    async with Server(RecordingRobot()) as server:
        avoid = server.connect("Collision Avoidance", priority=1)
        nav = server.connect("Simple Navigation", priority=9)
        await asyncio.gather(avoid.submit(Command.reset()), nav.submit(Command.reset()))
        await nav.submit(Command.go_forward(0.3))
        await asyncio.gather(avoid.submit(Command.turn_left(20)), nav.submit(Command.go_forward()))
    lines = [r.getMessage() for r in caplog.records]
    assert lines[:3] == [
        "Server starts as process 0",
        "Collision Avoidance: client 1",
        "Simple Navigation: client 2",
    ]
    verdict_lines = [line for line in lines if line.split()[0] in ("Accepted", "Rejected")]
    assert verdict_lines == [
        "Accepted RESET from 1",
        "Rejected RESET from 2",
        "Accepted GO-FRWD from 2",
        "Accepted TURN-LEFT from 1",
        "Rejected GO-FRWD from 2",
    ]


async def test_priorities_change_at_run_time() -> None:
    async with Server(RecordingRobot()) as server:
        a, b = server.connect("a", priority=2), server.connect("b", priority=8)
        before = await asyncio.gather(a.submit(Command.stop()), b.submit(Command.reset()))
        server.set_priority("b", 1)
        after = await asyncio.gather(a.submit(Command.stop()), b.submit(Command.reset()))
    assert [v.outcome for v in before] == [Outcome.ACCEPTED, Outcome.REJECTED]
    assert [v.outcome for v in after] == [Outcome.REJECTED, Outcome.ACCEPTED]
    assert after[1].priority == 1


async def test_a_failing_robot_gives_failed_verdicts_and_is_stopped() -> None:
    robot = RecordingRobot(fail_on=lambda c: c.name is CommandName.GO_BKWD)
    async with Server(robot) as server:
        nav = server.connect("nav", priority=5)
        ok = await nav.submit(Command.go_forward(0.2))
        bad = await nav.submit(Command.go_backward(0.2))
        stops_after_failure = robot.stops
        again = await nav.submit(Command.go_forward(0.2))
    assert ok.outcome is Outcome.ACCEPTED
    assert bad.outcome is Outcome.FAILED and "RobotError" in bad.reason
    assert stops_after_failure == 1
    assert again.outcome is Outcome.ACCEPTED


async def test_a_crashing_client_is_disconnected_and_others_go_on(
    caplog: pytest.LogCaptureFixture,
) -> None:
    async with Server(RecordingRobot(delay=0.01)) as server:
        steady = server.connect("steady", priority=9)
        seen: list[Verdict] = []

        async def crash(client: Client) -> None:
            assert hasattr(client, "submit_nowait")
            seen.append(await client.submit(Command.go_forward(0.1)))
            raise ValueError("a bug in a behaviour")

        crasher = server.run_client("crasher", crash, priority=3)
        await asyncio.sleep(0.05)
        assert not crasher.connected
        with pytest.raises(UnknownClient):
            server.client("crasher")
        verdict = await steady.submit(Command.go_forward(0.2))
    assert verdict.outcome is Outcome.ACCEPTED
    assert [v.outcome for v in seen] == [Outcome.ACCEPTED]
    assert "crashed" in caplog.text and "a bug in a behaviour" in caplog.text


async def test_disconnecting_refuses_pending_commands() -> None:
    async with Server(RecordingRobot(delay=0.02)) as server:
        a, b = server.connect("a", priority=1), server.connect("b", priority=2)
        busy = a.submit_nowait(Command.go_forward(0.2))
        await asyncio.sleep(0.005)
        waiting = b.submit_nowait(Command.turn_left(10))
        b.disconnect()
        assert (await waiting).outcome is Outcome.REFUSED
        assert (await busy).outcome is Outcome.ACCEPTED
        with pytest.raises(ClientDisconnected):
            b.submit_nowait(Command.stop())
        # The name is free again.
        server.connect("b", priority=2)


async def test_leaving_refuses_pending_and_stops_the_robot() -> None:
    robot = RecordingRobot(delay=0.02)
    async with Server(robot) as server:
        a, b = server.connect("a", priority=1), server.connect("b", priority=2)
        busy = a.submit_nowait(Command.go_forward(0.2))
        await asyncio.sleep(0.005)
        waiting = b.submit_nowait(Command.go_backward(0.2))
    assert (await busy).outcome is Outcome.ACCEPTED  # the in-flight execute finished
    assert (await waiting).outcome is Outcome.REFUSED
    assert "stopping" in (await waiting).reason
    assert robot.motion is Motion.STOPPED and robot.stops >= 1
    with pytest.raises(ServerStopped):
        a.submit_nowait(Command.stop())
    with pytest.raises(ServerStopped):
        server.connect("c")


async def test_shutdown_cancels_an_execute_that_hangs() -> None:
    robot = RecordingRobot(delay=30.0)
    async with Server(robot, shutdown_timeout=0.05) as server:
        stuck = server.connect("a").submit_nowait(Command.go_forward(0.2))
        await asyncio.sleep(0.01)
    verdict = await stuck
    assert verdict.outcome is Outcome.FAILED and "stopped while" in verdict.reason
    assert robot.stops >= 1


@pytest.mark.parametrize(
    ("make", "field", "value"),
    [
        (lambda: Command.go_forward(speed=-0.1), "speed", "-0.1"),
        (lambda: Command.go_forward(speed=math.nan), "speed", "nan"),
        (lambda: Command.go_forward(speed=math.inf), "speed", "inf"),
        (lambda: Command.turn_left(angle=0), "angle", "0"),
        (lambda: Command.velocity(linear=math.nan, angular=0.0), "linear", "nan"),
        (lambda: Command(name=CommandName.GO_FRWD), "speed", "GO-FRWD"),
        (lambda: Command(name="JUMP"), "name", "JUMP"),
        (lambda: ServerConfig(idle_after=-1), "idle_after", "-1"),
    ],
)
def test_bad_values_name_the_field_and_the_value(
    make: Callable[[], object], field: str, value: str
) -> None:
    with pytest.raises(ValidationError) as caught:
        make()
    assert field in str(caught.value) and value in str(caught.value)


async def test_bad_priorities_and_names_are_refused_at_the_call() -> None:
    async with Server(RecordingRobot()) as server:
        with pytest.raises(ValidationError, match=r"priority[\s\S]*11"):
            server.connect("x", priority=11)
        client = server.connect("x", priority=3)
        with pytest.raises(ValidationError, match=r"priority[\s\S]*0"):
            client.submit_nowait(Command.stop(), priority=0)
        with pytest.raises(ValidationError, match=r"priority[\s\S]*11"):
            server.set_priority("x", 11)
        with pytest.raises(UnknownClient, match="'ghost'"):
            server.set_priority("ghost", 3)
        with pytest.raises(ValueError, match="already connected"):
            server.connect("x")
        with pytest.raises(TypeError, match="command"):
            client.submit_nowait("GO-FRWD")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="Robot protocol"):
        Server(object())  # type: ignore[arg-type]


async def test_submitting_before_start_raises_at_once() -> None:
    server = Server(RecordingRobot())
    client = server.connect("early")
    with pytest.raises(ServerStopped):
        await asyncio.wait_for(client.submit(Command.stop()), timeout=1.0)


async def test_an_error_in_the_body_comes_out_as_itself_and_the_robot_stops() -> None:
    robot = RecordingRobot()
    with pytest.raises(ZeroDivisionError):
        async with Server(robot) as server:
            await server.connect("nav").submit(Command.go_forward(0.2))
            1 / 0  # noqa: B018
    assert robot.motion is Motion.STOPPED


async def test_cancelling_the_body_cancels_the_server_cleanly() -> None:
    robot = RecordingRobot()
    started = asyncio.Event()

    async def body() -> None:
        async with Server(robot) as server:
            await server.connect("nav").submit(Command.go_forward(0.2))
            started.set()
            await asyncio.sleep(3600)

    task = asyncio.create_task(body())
    await started.wait()
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert robot.motion is Motion.STOPPED


async def test_a_steady_stream_of_submissions_cannot_put_decisions_off() -> None:
    """Settling waits for a quiet turn, but at most settle_max_turns: a client that
    submits on every turn of the loop still gets decisions while it floods."""
    robot = RecordingRobot()
    async with Server(robot, settle_max_turns=4) as server:
        flood = server.connect("flood", priority=5)
        for _ in range(200):
            flood.submit_nowait(Command.go_forward(0.2))
            await asyncio.sleep(0)
        during = robot.executed_count
    assert during >= 200 // (4 + 2)


async def test_a_robot_whose_execute_and_stop_both_fail_still_gets_every_verdict() -> None:
    robot = RecordingRobot(fail_on=lambda c: c.name is CommandName.GO_BKWD)
    robot.stop_fails = True
    async with Server(robot) as server:
        a, b = server.connect("a", priority=2), server.connect("b", priority=5)
        bad, lost = await asyncio.gather(
            a.submit(Command.go_backward(0.2)), b.submit(Command.go_forward(0.2))
        )
        assert bad.outcome is Outcome.FAILED and "stopping failed too" in bad.reason
        assert lost.outcome is Outcome.REJECTED
        robot.stop_fails = False
        after = await b.submit(Command.go_forward(0.2))  # the arbiter is still there
    assert after.outcome is Outcome.ACCEPTED
    assert sum(server.verdict_counts.values()) == 3


async def test_failures_are_logged_once_per_run_of_failures(
    caplog: pytest.LogCaptureFixture,
) -> None:
    robot = RecordingRobot(fail_on=lambda c: c.name is CommandName.GO_BKWD)
    async with Server(robot) as server:
        nav = server.connect("nav")
        for _ in range(5):
            assert (await nav.submit(Command.go_backward(0.2))).outcome is Outcome.FAILED
        await nav.submit(Command.go_forward(0.2))
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and "failed to execute" in errors[0].getMessage()
    assert "after 5 failed commands" in caplog.text


async def test_cancelled_while_leaving_it_still_stops_the_robot_and_ends_its_tasks() -> None:
    robot = RecordingRobot(delay=0.5)

    async def body() -> None:
        async with Server(robot) as server:
            server.connect("a").submit_nowait(Command.go_forward(0.2))
            await asyncio.sleep(0.05)  # leave while the GO-FRWD is executing

    task = asyncio.create_task(body())
    await asyncio.sleep(0.1)  # ... and cancel while the server waits for it
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert robot.motion is Motion.STOPPED and robot.stops >= 1
    others = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
    assert not [t.get_name() for t in others if t.get_name().startswith("server-")]


async def test_the_bodys_error_survives_a_failing_stop_on_the_way_out(
    caplog: pytest.LogCaptureFixture,
) -> None:
    robot = RecordingRobot()
    robot.stop_fails = True
    with pytest.raises(ZeroDivisionError):
        async with Server(robot):
            1 / 0  # noqa: B018
    assert "robot.stop() failed" in caplog.text
