"""Property tests of the server's rules 2-4 and 7-8 under random interleavings of
submissions, yields, disconnects, priority changes, locks, emergency exits and
shutdown (hypothesis drives the script; virtual time keeps it deterministic)."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from commanding_sensors import (
    ClientDisconnected,
    Command,
    Outcome,
    RobotError,
    Server,
    ServerStopped,
    Verdict,
    clock,
)
from commanding_sensors.decision import refuses
from commanding_sensors.testing import RecordingRobot

CLIENTS = 4

command_kinds = st.sampled_from(["fwd", "bkwd", "left", "right", "stop", "reset", "vel"])
priorities = st.integers(1, 10)
client_index = st.integers(0, CLIENTS - 1)

ops = st.one_of(
    st.tuples(
        st.just("submit"),
        client_index,
        st.none() | priorities,
        command_kinds,
        st.none() | st.sampled_from([0.05, 0.5]),
    ),
    st.tuples(st.just("yield"), st.integers(0, 4)),
    st.tuples(st.just("sleep"), st.sampled_from([0.01, 0.1, 0.6])),
    st.tuples(st.just("disconnect"), client_index),
    st.tuples(st.just("reconnect"), client_index, priorities),
    st.tuples(st.just("priority"), client_index, priorities),
    st.tuples(st.just("lock"), priorities),
    st.tuples(st.just("unlock")),
    st.tuples(st.just("trigger")),
    st.tuples(st.just("release")),
    st.tuples(st.just("shutdown")),
    st.tuples(st.just("stop_breaks")),
    st.tuples(st.just("stop_works")),
    st.tuples(st.just("withdraw"), st.integers(1, 4)),
)


def make_command(kind: str, n: int) -> Command:
    speed = 0.01 * (n % 50 + 1)
    return {
        "fwd": lambda: Command.go_forward(speed),
        "bkwd": lambda: Command.go_backward(speed),
        "left": lambda: Command.turn_left(5 + n % 90),
        "right": lambda: Command.turn_right(5 + n % 90),
        "stop": lambda: Command.stop(),
        "reset": lambda: Command.reset(),
        "vel": lambda: Command.velocity(speed, 0.1),
    }[kind]()


@dataclass
class Sent:
    command: Command
    future: asyncio.Future[Verdict]


async def play(script: list[tuple[object, ...]], turns: int, seed: int) -> None:
    submitted: list[Sent] = []
    priority_of: dict[int, int] = {}
    violations: list[str] = []
    executed_ids: list[int] = []

    def on_execute(command: Command) -> None:
        executed_ids.append(id(command))
        priority = priority_of[id(command)]
        if refuses(command, priority, server.lock_priority, server.emergency):
            violations.append(f"{command} at priority {priority} ran through a lock")

    robot = RecordingRobot(turns=turns, fail_on=lambda c: c.speed == 0.13, on_execute=on_execute)
    server = Server(robot, seed=seed, deadman=0.3, idle_after=0.2)
    async with server:
        stream = server.subscribe()
        clients = [server.connect(f"c{i}", priority=1 + i * 3) for i in range(CLIENTS)]
        locks = []
        exit = server.emergency_exit("bumpers")
        for n, op in enumerate(script):
            match op:
                case ("submit", int(i), priority, str(kind), ttl):
                    base = make_command(kind, n)
                    command = base.model_copy(update={"ttl": ttl}) if ttl else base
                    assert priority is None or isinstance(priority, int)
                    try:
                        future = clients[i].submit_nowait(
                            command,
                            priority=priority,
                        )
                    except (ClientDisconnected, ServerStopped):
                        continue
                    priority_of[id(command)] = (
                        priority if isinstance(priority, int) else clients[i].priority
                    )
                    submitted.append(Sent(command, future))
                case ("yield", int(k)):
                    for _ in range(k):
                        await asyncio.sleep(0)
                case ("sleep", float(dt)):
                    await asyncio.sleep(dt)
                case ("disconnect", int(i)):
                    clients[i].disconnect()
                case ("reconnect", int(i), int(p)):
                    if not clients[i].connected and server.running:
                        clients[i] = server.connect(f"c{i}", priority=p)
                case ("priority", int(i), int(p)):
                    if clients[i].connected:
                        server.set_priority(clients[i].name, p)
                case ("lock", int(p)):
                    locks.append(server.lock(p))
                case ("unlock",):
                    if locks:
                        locks.pop(0).release()
                case ("trigger",):
                    if robot.stop_fails:
                        with pytest.raises(RobotError):
                            await exit.trigger("test")
                    else:
                        await exit.trigger("test")
                        assert robot.motion.value == "stopped"
                case ("stop_breaks",):
                    robot.stop_fails = True
                case ("stop_works",):
                    robot.stop_fails = False
                case ("release",):
                    exit.release()
                case ("withdraw", int(k)):
                    if len(submitted) >= k:
                        submitted[-k].future.cancel()  # its submitter gives up waiting
                case ("shutdown",):
                    break
        robot.stop_fails = False  # so that leaving can stop it
    history = server.history

    # Rule 4: every submitted command has exactly one verdict (answering twice raises
    # inside the server; here: every future is resolved and the counts add up).  A
    # submitter that gave up hears nothing; its verdict is on the server's stream.
    assert all(sent.future.done() for sent in submitted)
    streamed = {id(r.command): r async for r in stream if isinstance(r, Verdict)}
    verdicts = [
        streamed[id(sent.command)] if sent.future.cancelled() else sent.future.result()
        for sent in submitted
    ]
    assert all(streamed[id(s.command)] == v for s, v in zip(submitted, verdicts, strict=True))
    assert sum(server.verdict_counts.values()) == len(submitted)
    assert len({v.id for v in verdicts}) == len(verdicts)

    # Rule 3: only accepted (and failed) commands reached the robot, each once, in
    # decision order; nothing rejected, refused or expired ever ran later.
    ran = {Outcome.ACCEPTED, Outcome.FAILED}
    by_id = {id(sent.command): v for sent, v in zip(submitted, verdicts, strict=True)}
    assert len(executed_ids) == len(set(executed_ids))
    assert all(by_id[i].outcome in ran for i in executed_ids)
    assert sorted(executed_ids) == sorted(i for i, v in by_id.items() if v.outcome in ran)
    decisions_in_execution_order = [by_id[i].decision or 0 for i in executed_ids]
    assert decisions_in_execution_order == sorted(set(decisions_in_execution_order))

    # Rules 2-3: each decision's winner has the highest priority of what was pending.
    for decision in history:
        if decision.winner is not None and decision.losers:
            assert decision.winner.priority <= min(s.priority for s in decision.losers)
    for v in verdicts:
        if v.outcome is Outcome.REJECTED:
            assert v.executed is not None and v.executed.priority <= v.priority

    # Rules 7-8: nothing ran through a lock or an engaged emergency exit.
    assert violations == []
    # Every fault or shutdown leaves the robot stopped (once it can be stopped).
    assert robot.motion.value == "stopped"


@settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
@given(
    script=st.lists(ops, min_size=1, max_size=40),
    turns=st.integers(0, 3),
    seed=st.integers(0, 3),
)
def test_rules_hold_under_random_interleavings(
    script: list[tuple[object, ...]], turns: int, seed: int
) -> None:
    clock.run(play(script, turns, seed))
