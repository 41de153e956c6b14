"""The arbitration core driven by hand, with no event loop: the server's rules as
plain method calls and the outputs they produce (issue 10, h11-style)."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from commanding_sensors import Command, Outcome
from commanding_sensors.arbitration import (
    Answer,
    Arbitration,
    DecisionData,
    NoticeData,
    Pending,
    ServerConfig,
)


def answers(core: Arbitration) -> list[Answer]:
    return [out for out in core.drain() if isinstance(out, Answer)]


def started(**settings: object) -> Arbitration:
    core = Arbitration(ServerConfig.model_validate(settings))
    core.start()
    core.drain()
    return core


def test_the_docstring_example_runs_as_written() -> None:
    core = Arbitration(ServerConfig())
    core.start()
    nav = core.connect("nav", 9, now=0.0)
    pending = core.submit(nav, Command.go_forward(0.3), None, now=0.0)
    winner = core.decide(core.take(), now=0.0)
    assert winner is pending
    core.executed(Outcome.ACCEPTED, "", now=0.0)
    assert [out.outcome for out in core.drain() if isinstance(out, Answer)] == [Outcome.ACCEPTED]


def test_the_highest_priority_wins_and_the_losers_hear_what_ran() -> None:
    core = started()
    avoid, nav = core.connect("avoid", 1, 0.0), core.connect("nav", 9, 0.0)
    core.drain()
    core.submit(nav, Command.go_forward(0.3), None, 1.0)
    turn = core.submit(avoid, Command.turn_left(20.0), None, 1.0)
    assert core.decide(core.take(), 1.0) is turn
    core.executed(Outcome.ACCEPTED, "", 1.5)
    outs = core.drain()
    verdicts = [o for o in outs if isinstance(o, Answer)]
    assert [(v.pending.client.name, v.outcome) for v in verdicts] == [
        ("avoid", Outcome.ACCEPTED),
        ("nav", Outcome.REJECTED),
    ]
    assert all(v.executed is turn for v in verdicts)
    assert isinstance(outs[-1], DecisionData) and outs[-1].winner is turn
    assert [o.event for o in outs if isinstance(o, NoticeData)] == ["control"]
    assert core.control is avoid and core.last_accept == 1.5


def test_a_lock_and_an_emergency_refuse_what_they_must_at_once() -> None:
    core = started()
    a = core.connect("a", 5, 0.0)
    low = core.submit(a, Command.go_forward(0.3), 8, 0.0)
    high = core.submit(a, Command.go_forward(0.3), 2, 0.0)
    stop = core.submit(a, Command.stop(), 3, 0.0)
    lock = core.lock(5, "test", 0.0)
    assert [v.pending for v in answers(core)] == [low]
    core.unlock(lock, 0.0)
    core.drain()
    bumpers = core.exit("bumpers")
    core.raise_emergency(bumpers)  # before the robot's stop: nothing answered yet
    assert core.outbox == [] and core.emergency
    core.emergency_raised(bumpers, "hit", True, 0.0)
    refused = [v.pending for v in answers(core) if v.outcome is Outcome.REFUSED]
    assert refused == [high] and list(core.pending.values()) == [stop]


def test_a_withdrawn_command_is_answered_once_and_never_decided() -> None:
    core = started()
    a = core.connect("a", 5, 0.0)
    gone = core.submit(a, Command.go_forward(0.3), None, 0.0)
    core.withdraw(gone, 0.1)
    assert [v.outcome for v in answers(core)] == [Outcome.WITHDRAWN]
    assert core.take() == []
    taken = core.submit(a, Command.go_forward(0.3), None, 0.2)
    batch = core.take()
    core.withdraw(taken, 0.3)  # its decision has begun: too late to withdraw
    assert core.outbox == []
    assert core.decide(batch, 0.3) is taken


def test_an_abandoned_decision_answers_everything_in_it() -> None:
    core = started()
    clients = [core.connect(f"c{i}", 1 + i, 0.0) for i in range(3)]
    for c in clients:
        core.submit(c, Command.go_forward(0.3), None, 0.0)
    core.decide(core.take(), 0.0)
    core.abandon("the server stopped while it was executing", 0.5)
    outcomes = sorted(v.outcome for v in answers(core))
    assert outcomes == [Outcome.FAILED, Outcome.REFUSED, Outcome.REFUSED]
    assert core.executing is None


def test_a_decision_keeps_at_most_decision_keep_of_each_kind() -> None:
    core = started(decision_keep=3, history_size=2)
    a = core.connect("a", 5, 0.0)
    for _ in range(3):
        for _ in range(10):
            core.submit(a, Command.go_forward(0.3), None, 0.0)
        core.decide(core.take(), 0.0)
        core.executed(Outcome.ACCEPTED, "", 0.0)
    assert len(core.history) == 2
    assert all(len(d.losers) == 3 and d.omitted == 6 for d in core.history)


events = st.lists(
    st.one_of(
        st.tuples(st.just("submit"), st.integers(0, 2), st.integers(1, 10)),
        st.tuples(st.just("withdraw"), st.integers(0, 5)),
        st.tuples(st.just("decide"), st.sampled_from([Outcome.ACCEPTED, Outcome.FAILED])),
        st.tuples(st.just("lock"), st.integers(1, 10)),
        st.tuples(st.just("unlock")),
        st.tuples(st.just("trigger")),
        st.tuples(st.just("release")),
        st.tuples(st.just("disconnect"), st.integers(0, 2)),
    ),
    max_size=40,
)


@settings(max_examples=200, derandomize=True, deadline=None)
@given(script=events)
def test_every_submission_is_answered_exactly_once(script: list[tuple[object, ...]]) -> None:
    core = started()
    clients = [core.connect(f"c{i}", 5, 0.0) for i in range(3)]
    submitted: list[Pending] = []
    locks = []
    bumpers = core.exit("bumpers")
    executed: list[Pending] = []
    for now, event in enumerate(script):
        match event:
            case ("submit", int(i), int(priority)):
                if clients[i].connected:
                    command = Command.go_forward(0.3) if priority % 2 else Command.stop()
                    submitted.append(core.submit(clients[i], command, priority, now))
            case ("withdraw", int(k)):
                if submitted:
                    core.withdraw(submitted[-1 - k % len(submitted)], now)
            case ("decide", Outcome() as outcome):
                winner = core.decide(core.take(), now)
                if winner is not None:
                    executed.append(winner)
                    core.executed(outcome, "", now)
            case ("lock", int(priority)):
                locks.append(core.lock(priority, "", now))
            case ("unlock",):
                if locks:
                    core.unlock(locks.pop(), now)
            case ("trigger",):
                core.raise_emergency(bumpers)
                core.emergency_raised(bumpers, "", True, now)
            case ("release",):
                core.release_emergency(bumpers, now)
            case ("disconnect", int(i)):
                core.disconnect(clients[i], now)
    core.shut(len(script), "stopping")
    verdicts = [o for o in core.drain() if isinstance(o, Answer)]
    assert sorted(v.pending.id for v in verdicts) == [p.id for p in submitted]
    assert all(p.answered for p in submitted)
    ran = [v.pending for v in verdicts if v.outcome in (Outcome.ACCEPTED, Outcome.FAILED)]
    assert sorted(p.id for p in ran) == sorted(p.id for p in executed)
    assert sum(core.verdict_counts.values()) == len(submitted)
