"""Control holds, heartbeat locks and per-client limits in the arbitration core,
driven by hand with the time given to each event (issue 16).  The same rules
through the asyncio server, in virtual time, are in ``test_streams.py``."""

from __future__ import annotations

import math
from collections.abc import Sequence

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from commanding_sensors import Command, Outcome
from commanding_sensors.arbitration import (
    Answer,
    Arbitration,
    ClientEntry,
    ClientLimitExceeded,
    ClientSettings,
    DecisionData,
    LockError,
    NoticeData,
    Pending,
    ServerConfig,
)
from commanding_sensors.robot import CommandOutOfLimits


def started(**config: object) -> Arbitration:
    core = Arbitration(ServerConfig.model_validate(config))
    core.start()
    core.drain()
    return core


def answers(core: Arbitration) -> list[Answer]:
    return [out for out in core.drain() if isinstance(out, Answer)]


def notices(outs: Sequence[object]) -> list[tuple[str, str | None]]:
    return [(o.event, o.client) for o in outs if isinstance(o, NoticeData)]


def run(core: Arbitration, now: float) -> Pending | None:
    """One decision over everything pending at ``now``, its winner accepted."""
    winner = core.decide(core.take(), now)
    if winner is not None:
        core.executed(Outcome.ACCEPTED, "", now)
    return winner


def connect(core: Arbitration, name: str, priority: int, **settings: object) -> ClientEntry:
    return core.connect(name, priority, 0.0, ClientSettings.model_validate(settings))


# ---------------------------------------------------------------------- control holds


def test_a_hold_rejects_lower_priorities_until_it_lapses() -> None:
    core = started()
    teleop = connect(core, "teleop", 1, hold=0.3)
    nav = connect(core, "nav", 9)
    core.submit(teleop, Command.velocity(0.2, 0.1), None, 1.0)
    won = run(core, 1.0)
    outs = core.drain()
    assert ("hold", "teleop") in notices(outs) and core.holder is teleop
    assert core.next_deadline == pytest.approx(1.3)
    lost = core.submit(nav, Command.velocity(0.5, 0.0), None, 1.1)
    [verdict] = answers(core)
    assert verdict.pending is lost and verdict.outcome is Outcome.REJECTED
    assert verdict.executed is won and verdict.decision is None
    assert verdict.reason == "held by teleop (client 1): lost to VELOCITY from 1"
    assert core.pending == {}  # answered at once, nothing for the arbiter to do
    # At 1.3 the hold is over: the next navigator command wins, control changes.
    core.submit(nav, Command.velocity(0.5, 0.0), None, 1.3)
    outs = core.drain()
    assert notices(outs) == [("hold-end", "teleop")] and core.holder is None
    assert run(core, 1.3) is not None and core.control is nav
    assert ("control", "nav") in notices(core.drain())
    assert core.next_deadline == math.inf


def test_each_accepted_command_renews_the_hold() -> None:
    core = started()
    teleop, nav = connect(core, "teleop", 1, hold=0.3), connect(core, "nav", 9)
    for k in range(5):  # every 0.2 s, within the hold
        core.submit(teleop, Command.velocity(0.2, 0.0), None, 0.2 * k)
        run(core, 0.2 * k)
        core.submit(nav, Command.velocity(0.5, 0.0), None, 0.2 * k + 0.1)
    outcomes = [(a.pending.client.name, a.outcome) for a in answers(core)]
    assert ("nav", Outcome.ACCEPTED) not in outcomes
    assert notices(core.drain()) == []  # one hold, never ended
    core.tick(0.8 + 0.3)
    assert notices(core.drain()) == [("hold-end", "teleop")]


def test_a_hold_begun_after_a_submission_rejects_it_at_its_decision() -> None:
    core = started()
    teleop, nav = connect(core, "teleop", 1, hold=0.3), connect(core, "nav", 9)
    core.submit(teleop, Command.velocity(0.2, 0.0), None, 0.0)
    batch = core.take()
    core.decide(batch, 0.0)
    waiting = core.submit(nav, Command.velocity(0.5, 0.0), None, 0.0)  # while executing
    core.executed(Outcome.ACCEPTED, "", 0.0)
    core.drain()
    assert core.decide(core.take(), 0.01) is None
    outs = core.drain()
    [verdict] = [o for o in outs if isinstance(o, Answer)]
    assert verdict.pending is waiting and verdict.outcome is Outcome.REJECTED
    [decision] = [o for o in outs if isinstance(o, DecisionData)]
    assert decision.winner is None and decision.losers == [waiting]
    assert verdict.decision == decision.id


def test_higher_and_equal_priorities_and_the_holder_itself_are_not_held() -> None:
    core = started()
    teleop = connect(core, "teleop", 5, hold=1.0)
    avoid, peer = connect(core, "avoid", 1), connect(core, "peer", 5)
    core.submit(teleop, Command.velocity(0.2, 0.0), None, 0.0)
    run(core, 0.0)
    core.drain()
    core.submit(teleop, Command.stop(), 9, 0.1)  # its own, even below its hold
    core.submit(peer, Command.velocity(0.1, 0.0), None, 0.1)
    core.submit(avoid, Command.turn_left(30.0), None, 0.1)
    assert answers(core) == []
    winner = run(core, 0.1)
    assert winner is not None and winner.client is avoid
    assert core.holder is teleop  # avoid has no hold; teleop's goes on


def test_release_and_disconnect_end_a_hold_early() -> None:
    core = started()
    teleop, nav = connect(core, "teleop", 1, hold=math.inf), connect(core, "nav", 9)
    core.submit(teleop, Command.velocity(0.2, 0.0), None, 0.0)
    run(core, 0.0)
    assert core.next_deadline == math.inf and core.holder is teleop  # never lapses
    core.drain()
    core.release(teleop, 5.0)
    assert notices(core.drain()) == [("hold-end", "teleop")]
    core.submit(teleop, Command.velocity(0.2, 0.0), None, 6.0)
    run(core, 6.0)
    core.disconnect(teleop, 7.0)
    assert notices(core.drain())[-2:] == [("hold-end", "teleop"), ("disconnect", "teleop")]
    core.submit(nav, Command.velocity(0.5, 0.0), None, 7.0)
    assert run(core, 7.0) is not None and core.holders == []


def test_stop_with_release_stops_the_robot_then_hands_over() -> None:
    core = started()
    teleop, nav = connect(core, "teleop", 1, hold=0.5), connect(core, "nav", 9)
    core.submit(teleop, Command.velocity(0.2, 0.0), None, 0.0)
    run(core, 0.0)
    core.submit(teleop, Command.stop(), None, 0.1, release=True)
    stop = run(core, 0.1)
    assert stop is not None and stop.command == Command.stop()
    outs = core.drain()
    assert notices(outs)[-1] == ("hold-end", "teleop") and core.holder is None
    core.submit(nav, Command.velocity(0.5, 0.0), None, 0.2)
    assert run(core, 0.2) is not None  # well within 0.5 s of the STOP


def test_hold_zero_is_the_papers_rule() -> None:
    core = started()
    teleop, nav = connect(core, "teleop", 1), connect(core, "nav", 9)
    core.submit(teleop, Command.velocity(0.2, 0.0), None, 0.0)
    run(core, 0.0)
    core.submit(nav, Command.velocity(0.5, 0.0), None, 0.05)
    winner = run(core, 0.05)
    assert winner is not None and winner.client is nav
    assert core.holders == [] and core.next_deadline == math.inf


def test_the_server_wide_default_hold_applies_to_clients_without_one() -> None:
    core = started(default_hold=0.25)
    assert core.connect("a", 5, 0.0).hold == 0.25
    assert connect(core, "b", 5, hold=0.0).hold == 0.0
    with pytest.raises(ValidationError, match="hold"):
        ClientSettings(hold=-1.0)
    with pytest.raises(ValidationError, match="default_hold"):
        ServerConfig(default_hold=-0.1)


# ---------------------------------------------------------------------- heartbeat locks


def test_a_heartbeat_lock_is_engaged_until_renewed_and_again_on_silence() -> None:
    core = started()
    joystick = core.lock(3, "deadman", 0.0, timeout=0.5)
    nav = connect(core, "nav", 9)
    assert joystick.engaged and core.lock_priority == 3
    core.drain()
    refused = core.submit(nav, Command.velocity(0.5, 0.0), None, 0.1)
    assert [a.outcome for a in answers(core)] == [Outcome.REFUSED] and refused.answered
    core.renew(joystick, 0.2)
    assert not joystick.engaged and core.lock_priority is None
    assert notices(core.drain()) == [("unlock", "deadman")]
    for t in (0.4, 0.6, 0.8):
        core.renew(joystick, t)
    waiting = core.submit(nav, Command.velocity(0.5, 0.0), None, 1.0)
    assert not waiting.answered  # pending: the lock is released
    core.tick(1.3)  # renewed last at 0.8: engaged at 1.3, refusing what is pending
    assert joystick.engaged and waiting.answered
    outs = core.drain()
    assert notices(outs) == [("lock", "deadman")]
    assert [a.reason for a in outs if isinstance(a, Answer)] == ["locked at priority 3"]


def test_a_lapse_between_two_events_counts_at_the_next_event() -> None:
    core = started()
    joystick = core.lock(3, "deadman", 0.0, timeout=0.5)
    nav = connect(core, "nav", 9)
    core.renew(joystick, 0.0)
    core.drain()
    core.submit(nav, Command.velocity(0.5, 0.0), None, 0.7)  # nobody ticked at 0.5
    assert [a.outcome for a in answers(core)] == [Outcome.REFUSED]


def test_releasing_a_heartbeat_lock_removes_it_for_good() -> None:
    core = started()
    joystick = core.lock(3, "deadman", 0.0, timeout=0.5)
    core.renew(joystick, 0.0)
    core.unlock(joystick, 0.1)
    assert core.heartbeats == [] and core.next_deadline == math.inf
    core.tick(10.0)
    assert not joystick.engaged and core.lock_priority is None
    with pytest.raises(LockError, match="released"):
        core.renew(joystick, 11.0)
    with pytest.raises(LockError, match="no timeout"):
        core.renew(core.lock(5, "", 12.0), 12.0)
    with pytest.raises(ValidationError, match="timeout"):
        core.lock(5, "", 12.0, timeout=0.0)


# ---------------------------------------------------------------------- limits


def test_a_command_over_its_clients_limit_is_refused_naming_field_value_limit() -> None:
    core = started()
    nav = connect(core, "nav", 9, max_speed=0.5, max_turn_rate=0.4)
    assert core.limit(nav, Command.velocity(0.5, -0.4)) == (Command.velocity(0.5, -0.4), False)
    with pytest.raises(ClientLimitExceeded) as caught:
        core.limit(nav, Command.go_forward(0.8))
    assert (
        str(caught.value) == "GO-FRWD speed = 0.8: client 'nav' may go at most 0.5 m/s "
        "(max_speed=0.5)"
    )
    assert isinstance(caught.value, CommandOutOfLimits)
    with pytest.raises(ClientLimitExceeded, match=r"VELOCITY linear = -0\.7: .* 0\.5 m/s"):
        core.limit(nav, Command.velocity(-0.7, 0.0))
    with pytest.raises(ClientLimitExceeded, match=r"angular = 1\.0: .* 0\.4 rad/s"):
        core.limit(nav, Command.velocity(0.1, 1.0))
    assert core.limit(nav, Command.turn_left(90.0))[1] is False  # an angle, not a rate


def test_a_clamping_client_has_its_command_brought_down_to_its_limit() -> None:
    core = started()
    nav = connect(core, "nav", 9, max_speed=0.5, max_turn_rate=0.4, clamp=True)
    command, clamped = core.limit(nav, Command.velocity(-0.9, 1.2))
    assert clamped and command == Command.velocity(-0.5, 0.4)
    assert core.limit(nav, Command.go_backward(0.7)) == (Command.go_backward(0.5), True)
    with pytest.raises(ValidationError, match="max_speed"):
        ClientSettings(max_speed=0.0)


# ---------------------------------------------------------------------- bounded memory


def test_holds_and_heartbeats_leave_nothing_behind() -> None:
    core = started(history_size=4)
    locks = [core.lock(2, f"l{i}", 0.0, timeout=0.1) for i in range(3)]
    now = 0.0
    for round in range(200):
        entry = connect(core, f"c{round}", 1 + round % 10, hold=0.05)
        core.submit(entry, Command.velocity(0.1, 0.0), 1, now)
        run(core, now)
        for lock in locks:
            core.renew(lock, now)
        now += 0.01
        if round % 3 == 0:
            core.disconnect(entry, now)
        core.drain()
    core.tick(now + 1.0)
    assert core.holders == [] and core.holder is None and core.hold_priority is None
    for lock in locks:
        core.unlock(lock, now + 1.0)
    assert core.heartbeats == [] and core.locks == [] and core.next_deadline == math.inf
    assert all(entry.last_accepted is None for entry in core.clients.values())


# ---------------------------------------------------------------------- the property

HOLDS = (0.0, 0.05, 0.2, math.inf)
script = st.lists(
    st.one_of(
        st.tuples(st.just("submit"), st.integers(0, 3), st.none() | st.integers(1, 10)),
        st.tuples(st.just("decide"), st.sampled_from([Outcome.ACCEPTED, Outcome.FAILED])),
        st.tuples(st.just("wait"), st.sampled_from([0.0, 0.01, 0.04, 0.1, 0.3])),
        st.tuples(st.just("release"), st.integers(0, 3)),
    ),
    max_size=60,
)


@settings(max_examples=300, derandomize=True, deadline=None)
@given(
    priorities=st.lists(st.integers(1, 10), min_size=4, max_size=4),
    holds=st.lists(st.sampled_from(HOLDS), min_size=4, max_size=4),
    events=script,
)
def test_what_runs_comes_from_the_active_hold_or_else_the_highest_pending(
    priorities: list[int], holds: list[float], events: list[tuple[object, ...]]
) -> None:
    """A model of the rule, kept apart from the core: a client's hold is active
    while ``now < accepted + hold`` (renewed by each accepted command, at that
    command's priority) until it releases; a command is held back when another
    client's active hold is of higher priority.  The winner of every decision is
    the highest of the commands no hold holds back: from a holder or at least as
    high as the highest hold, and with no hold active the highest pending.  A
    command held back is rejected, and nothing rejected is ever executed."""
    core = started()
    clients = [
        connect(core, f"c{i}", p, hold=h)
        for i, (p, h) in enumerate(zip(priorities, holds, strict=True))
    ]
    until: dict[int, tuple[float, int]] = {}  # client index -> (its hold ends, its priority)
    now = 0.0
    executed: list[Pending] = []
    rejected: set[int] = set()

    def active() -> dict[int, tuple[float, int]]:
        return {i: v for i, v in until.items() if now < v[0]}

    def held(pending: Pending) -> bool:
        index = clients.index(pending.client)
        return any(j != index and prio < pending.priority for j, (_, prio) in active().items())

    for event in events:
        match event:
            case ("submit", int(i), priority):
                assert priority is None or isinstance(priority, int)
                pending = core.submit(clients[i], Command.velocity(0.1, 0.0), priority, now)
                assert pending.answered == held(pending)
            case ("wait", float(dt)):
                now += dt
            case ("release", int(i)):
                core.release(clients[i], now)
                until.pop(i, None)
            case ("decide", Outcome() as outcome):
                batch = core.take()
                free = [p for p in batch if not held(p)]
                winner = core.decide(batch, now)
                if not free:
                    assert winner is None
                    continue
                assert winner is not None and winner in free
                assert winner.priority == min(p.priority for p in free)
                holding = active()
                if holding:  # the wording: from the holder, or at least as high
                    top = min(prio for _, prio in holding.values())
                    assert winner.priority <= top or clients.index(winner.client) in holding
                else:
                    assert winner.priority == min(p.priority for p in batch)
                executed.append(winner)
                core.executed(outcome, "", now)
                index = clients.index(winner.client)
                if outcome is Outcome.ACCEPTED and holds[index] > 0:
                    until[index] = (now + holds[index], winner.priority)
        for answer in answers(core):
            if answer.outcome is Outcome.REJECTED:
                rejected.add(answer.pending.id)
    assert not rejected & {p.id for p in executed}
