"""Exactly once on the wire, without a port: the sans-I/O session core
(:mod:`commanding_sensors.serial.session`) driven through a million requests.

A small discrete-time model puts the real :class:`Numbering` (the driver's) and
:class:`Deduplicator` (the robot's) on two lossy, first-in first-out channels, as
a serial line is: frames are lost (dropped or corrupted: a receiver drops both),
delayed past the driver's timeout (so retries overlap late replies), the link goes
down when a request has had all its attempts (the driver fails what is in flight
and says ``HELLO`` again, same session), the robot's controller restarts
(``NOT_CONNECTED``), the driver itself restarts (a new session id), and most
requests are reads, so the 16-bit sequence number wraps many times between
commands.  The driver's policy is the one ``SerialRobot`` follows
(``docs/protocol.md``, "Exactly once").  After every run:

- no command was carried out twice;
- every command the driver took as acknowledged was carried out;
- every reply the driver took belonged to the request it answered.

Everything is seeded; time is a tick count, never the clock.
"""

from __future__ import annotations

import random
from collections import deque
from dataclasses import dataclass, field

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from commanding_sensors.serial.framing import SEQ_MODULO
from commanding_sensors.serial.session import (
    WINDOW,
    Arrival,
    Deduplicator,
    Numbering,
    Receipt,
    ahead,
)

HELLO, NOT_CONNECTED, TOO_OLD = -1, -2, -3
"""Request ids of a HELLO; reply payloads that are not a request's id."""


@dataclass(frozen=True)
class Schedule:
    """The faults and the mix of one run (rates per frame or per tick)."""

    loss: float = 0.02
    """Frames lost (1 % dropped + 1 % corrupted: a receiver discards both)."""
    delay: float = 0.01
    """Frames delivered ``late`` ticks late (later than the driver waits)."""
    late: int = 9
    in_flight: int = 3
    """Requests the driver keeps in flight at once (a STOP overtakes, reads overlap)."""
    commands: float = 0.05
    """Share of requests that are commands (the rest are reads)."""
    slow: float = 0.05
    """Share of commands whose reply comes ``slow_ticks`` after they were taken."""
    slow_ticks: int = 6
    restart_robot: float = 1e-5
    restart_driver: float = 1e-5
    cut: float = 2e-5
    """Ticks at which the line goes dead for ``cut_ticks`` (a disconnect mid-request)."""
    cut_ticks: int = 30
    timeout: int = 4
    retries: int = 2


@dataclass
class Outcome:
    requests: int = 0
    commands: int = 0
    accepted: int = 0
    failed: int = 0
    executions: dict[int, int] = field(default_factory=dict)
    """Command id -> times carried out."""
    accepted_ids: list[int] = field(default_factory=list)
    wraps: int = 0
    reconnects: int = 0
    robot_restarts: int = 0
    driver_restarts: int = 0
    repeats: int = 0
    too_old: int = 0
    stale: int = 0


class Line:
    """One direction: first in, first out; frames lost or late, seeded."""

    def __init__(self, rng: random.Random, s: Schedule) -> None:
        self.rng, self.s = rng, s
        self.queue: deque[tuple[int, tuple[int, int, int]]] = deque()
        self.last = 0
        self.dead_until = -1

    def send(self, now: int, frame: tuple[int, int, int]) -> None:
        r = self.rng.random()
        if now < self.dead_until or r < self.s.loss:
            return
        at = now + 1 + (self.s.late if r < self.s.loss + self.s.delay else 0)
        self.last = max(self.last, at)
        self.queue.append((self.last, frame))

    def arrived(self, now: int) -> list[tuple[int, int, int]]:
        out = []
        while self.queue and self.queue[0][0] <= now:
            out.append(self.queue.popleft()[1])
        return out


class Robot:
    """The robot's side: a :class:`Deduplicator`, commands carried out and counted."""

    def __init__(self, out: Outcome, deduplicator: type = Deduplicator) -> None:
        self.out = out
        self.make = deduplicator
        self.memory = deduplicator()
        self.connected = False
        self.busy: deque[tuple[int, int, object, tuple[int, int, int]]] = deque()
        """Commands taken whose reply is not sent yet: when, session generation,
        ticket, reply."""

    def restart(self) -> None:
        self.memory = self.make()
        self.connected = False
        self.busy.clear()  # a command being carried out is lost with the controller

    def receive(self, now: int, frame: tuple[int, int, int], line: Line, s: Schedule) -> None:
        seq, rid, session = frame
        if rid == HELLO:
            self.connected = True
            self.memory.hello(session, seq)
            line.send(now, (seq, HELLO, 0))
            return
        if not self.connected:
            line.send(now, (seq, NOT_CONNECTED, 0))
            return
        command = rid % 2 == 1  # odd ids are commands
        receipt = self.memory.receive(seq, command)
        if receipt.arrival is Arrival.TOO_OLD:
            self.out.too_old += 1
            line.send(now, (seq, TOO_OLD, 0))
        elif receipt.arrival is Arrival.REPEAT:
            self.out.repeats += 1
            line.send(now, receipt.reply)
        elif receipt.arrival is Arrival.IN_PROGRESS:
            self.out.repeats += 1
        elif not command:
            line.send(now, (seq, rid, 0))
        else:
            self.out.executions[rid] = self.out.executions.get(rid, 0) + 1
            reply = (seq, rid, 0)
            if line.rng.random() < s.slow:
                generation = getattr(self.memory, "generation", 0)
                self.busy.append((now + s.slow_ticks, generation, receipt.ticket, reply))
            else:
                self.memory.answered(receipt.ticket, reply)
                line.send(now, reply)

    def tick(self, now: int, line: Line) -> None:
        while self.busy and self.busy[0][0] <= now:
            _, generation, ticket, reply = self.busy.popleft()
            if generation == getattr(self.memory, "generation", 0):  # else: not sent
                self.memory.answered(ticket, reply)
                line.send(now, reply)


class Driver:
    """The driver's policy, as ``SerialRobot`` has it: numbered in order, a request
    sent again after ``timeout`` ticks up to ``retries`` times, then the link down:
    everything in flight fails and ``HELLO`` (same session) goes out until answered.
    """

    def __init__(
        self, rng: random.Random, out: Outcome, s: Schedule, retry_across_hello: bool = False
    ) -> None:
        self.rng, self.out, self.s = rng, out, s
        self.retry_across_hello = retry_across_hello
        """The driver before protocol 2: a link loss failed only the request that had
        had all its attempts; the others went on being sent, across the HELLO."""
        self.ids = 0
        self.restart()

    def restart(self) -> None:
        self.session = self.rng.randrange(2**32)
        self.numbers = Numbering(self.rng.randrange(SEQ_MODULO))
        self.pending: dict[int, list[int]] = {}  # seq -> [id, attempts, deadline]
        self.up = False
        self.hello: list[int] | None = None  # [seq, attempts, deadline]

    def link_down(self) -> None:
        for seq, (rid, _, _) in self.pending.items():
            self.numbers.release(seq)
            if rid % 2 == 1:
                self.out.failed += 1
        self.pending.clear()
        self.up = False
        self.hello = None

    def tick(self, now: int, line: Line, issue: bool) -> None:
        s = self.s
        if self.retry_across_hello:
            self.retry(now, line)
        if not self.up:
            if self.hello is None or self.hello[2] <= now:
                if self.hello is None:
                    seq = self.numbers.take()
                    assert seq is not None
                    self.numbers.release(seq)
                    self.hello = [seq, 0, 0]
                self.hello[1] += 1
                self.hello[2] = now + s.timeout
                line.send(now, (self.hello[0], HELLO, self.session))
            return
        if not self.retry_across_hello and not self.retry(now, line):
            return
        while issue and len(self.pending) < s.in_flight:
            seq = self.numbers.take()
            if seq is None:
                return
            if seq == 0:
                self.out.wraps += 1
            command = self.rng.random() < s.commands
            self.ids += 1
            rid = 2 * self.ids + int(command)
            self.out.requests += 1
            self.out.commands += command
            self.pending[seq] = [rid, 1, now + s.timeout]
            line.send(now, (seq, rid, 0))

    def retry(self, now: int, line: Line) -> bool:
        """Send again what timed out; give up on what had all its attempts (the link
        goes down: ``False``)."""
        for seq, request in list(self.pending.items()):
            if request[2] > now:
                continue
            if request[1] > self.s.retries:
                if self.retry_across_hello:
                    self.numbers.release(seq)
                    del self.pending[seq]
                    self.out.failed += request[0] % 2
                    self.up, self.hello = False, None
                else:
                    self.link_down()
                self.out.reconnects += 1
                return False
            request[1] += 1
            request[2] = now + self.s.timeout
            line.send(now, (seq, request[0], 0))
        return True

    def receive(self, frame: tuple[int, int, int]) -> None:
        seq, rid, _ = frame
        if rid == HELLO:
            if not self.up and self.hello is not None and self.hello[0] == seq:
                self.up = True
                self.hello = None
            return
        request = self.pending.get(seq)
        if request is None:
            self.out.stale += 1
            return
        if rid in (NOT_CONNECTED, TOO_OLD):
            self.numbers.release(seq)
            del self.pending[seq]
            if request[0] % 2 == 1:
                self.out.failed += 1
            if rid == NOT_CONNECTED:
                self.link_down()
            return
        assert rid == request[0], f"seq {seq}: the reply to request {rid} taken for {request[0]}"
        self.numbers.release(seq)
        del self.pending[seq]
        if rid % 2 == 1:
            self.out.accepted += 1
            self.out.accepted_ids.append(rid)


def run(
    requests: int,
    s: Schedule,
    seed: int,
    deduplicator: type = Deduplicator,
    retry_across_hello: bool = False,
) -> Outcome:
    rng = random.Random(seed)
    out = Outcome()
    to_robot, to_host = Line(random.Random(seed + 1), s), Line(random.Random(seed + 2), s)
    robot, driver = Robot(out, deduplicator), Driver(rng, out, s, retry_across_hello)
    now = 0
    while out.requests < requests or driver.pending or to_robot.queue or to_host.queue:
        now += 1
        r = rng.random()
        if r < s.cut:
            to_robot.dead_until = to_host.dead_until = now + s.cut_ticks
        elif r < s.cut + s.restart_robot:
            robot.restart()
            out.robot_restarts += 1
        elif r < s.cut + s.restart_robot + s.restart_driver and driver.up:
            driver.link_down()
            driver.restart()
            out.driver_restarts += 1
        for frame in to_robot.arrived(now):
            robot.receive(now, frame, to_host, s)
        robot.tick(now, to_host)
        for frame in to_host.arrived(now):
            driver.receive(frame)
        driver.tick(now, to_robot, out.requests < requests)
        if not driver.up and out.requests >= requests and not driver.pending:
            break
    return out


def check(out: Outcome) -> None:
    twice = [rid for rid, n in out.executions.items() if n > 1]
    assert not twice, f"{len(twice)} commands carried out twice"
    lost = [rid for rid in out.accepted_ids if out.executions.get(rid, 0) != 1]
    assert not lost, f"{len(lost)} acknowledged commands never carried out"


def test_a_million_requests_run_exactly_once() -> None:
    """1 % dropped + 1 % corrupted + delays, reconnections during retries, the
    sequence number wrapping about 15 times, controller and driver restarts."""
    out = run(1_000_000, Schedule(), seed=1)
    check(out)
    assert out.requests >= 1_000_000 and out.wraps >= 14
    assert out.accepted > 40_000 and out.failed > 0
    assert out.reconnects > 100 and out.repeats > 1000 and out.stale > 1000
    assert out.robot_restarts > 0 and out.driver_restarts > 0


def test_reads_alone_wrap_the_numbers_between_two_commands() -> None:
    """Issue 9's idle session: a command, then more than 65,536 reads, then a
    command numbered like a remembered one: it is new and carried out."""
    out = run(
        300_000,
        Schedule(loss=0.0, delay=0.0, commands=1e-4, restart_robot=0, restart_driver=0, cut=0),
        seed=2,
    )
    check(out)
    assert out.wraps >= 4 and out.commands >= 10
    assert out.accepted == out.commands == len(out.executions)


class Protocol1:
    """The emulator's memory before protocol 2: the last 64 commands by raw sequence
    number, forgotten at every ``HELLO``."""

    def __init__(self) -> None:
        self.memory: dict[int, bytes | None] = {}

    def hello(self, session: int, seq: int) -> bool:
        self.memory.clear()
        return True

    def receive(self, seq: int, command: bool) -> Receipt:
        if not command:
            return Receipt(Arrival.NEW)
        if seq in self.memory:
            reply = self.memory[seq]
            return Receipt(Arrival.IN_PROGRESS if reply is None else Arrival.REPEAT, reply)
        self.memory[seq] = None
        while len(self.memory) > 64:
            del self.memory[next(iter(self.memory))]
        return Receipt(Arrival.NEW, ticket=(0, seq))

    def answered(self, ticket: tuple[int, int], reply: bytes) -> None:
        if ticket[1] in self.memory:
            self.memory[ticket[1]] = reply


def test_the_model_finds_protocol_1s_double_executions() -> None:
    """Issue 9's first attack in the model: with the old memory and the old driver
    (retries sent on across the HELLO), commands are carried out twice."""
    out = run(200_000, Schedule(), seed=3, deduplicator=Protocol1, retry_across_hello=True)
    with pytest.raises(AssertionError, match="twice"):
        check(out)


def test_protocol_1_took_a_wrapped_command_for_a_retry() -> None:
    """Issue 9's second attack on the memory itself: a command, 65,535 reads, and a
    command with the first one's number.  Protocol 1 answered it from memory (an
    ACK for a command never carried out); protocol 2 carries it out."""
    memories: list[tuple[Protocol1 | Deduplicator, Arrival]] = [
        (Protocol1(), Arrival.REPEAT),
        (Deduplicator(), Arrival.NEW),
    ]
    for memory, then in memories:
        memory.hello(1, 4)
        first = memory.receive(5, command=True)
        assert first.ticket is not None
        memory.answered(first.ticket, b"ack")
        for seq in range(6, 5 + SEQ_MODULO):
            memory.receive(seq % SEQ_MODULO, command=False)
        assert memory.receive(5, command=True).arrival is then


@settings(max_examples=15, derandomize=True, deadline=None)
@given(
    st.builds(
        Schedule,
        loss=st.floats(0.0, 0.2),
        delay=st.floats(0.0, 0.2),
        late=st.integers(1, 20),
        in_flight=st.integers(1, 6),
        commands=st.floats(0.0, 1.0),
        slow=st.floats(0.0, 0.5),
        slow_ticks=st.integers(1, 20),
        restart_robot=st.floats(0.0, 1e-2),
        restart_driver=st.floats(0.0, 1e-2),
        cut=st.floats(0.0, 1e-2),
        cut_ticks=st.integers(1, 50),
        timeout=st.integers(2, 10),
        retries=st.integers(0, 4),
    ),
    st.integers(0, 2**16),
)
def test_any_fault_schedule_runs_exactly_once(schedule: Schedule, seed: int) -> None:
    check(run(20_000, schedule, seed))


def test_sequence_arithmetic() -> None:
    assert ahead(5, 65530) == 11 and ahead(65530, 5) == -11 and ahead(7, 7) == 0
    memory = Deduplicator()
    memory.hello(1, 65530)
    first = memory.receive(65535, command=True)
    assert first.arrival is Arrival.NEW and first.ticket is not None
    memory.answered(first.ticket, b"ack")
    assert memory.receive(65535, command=True).arrival is Arrival.REPEAT
    for seq in range(WINDOW):  # the window moves on past it, across the wrap
        memory.receive(seq, command=False)
    assert memory.receive(65535, command=True).arrival is Arrival.TOO_OLD
    assert memory.remembered == 0
    assert memory.hello(1, 9) is False and memory.hello(2, 10) is True


def test_numbering_keeps_the_oldest_request_inside_the_window() -> None:
    numbers = Numbering(65000, window=8)
    taken = [numbers.take() for _ in range(8)]
    assert taken == [(65000 + i) % SEQ_MODULO for i in range(8)]
    assert numbers.take() is None  # the oldest would fall behind the robot's window
    numbers.release(65001)
    assert numbers.take() is None  # still the oldest
    numbers.release(65000)
    assert numbers.take() == 65008 % SEQ_MODULO
