"""Sessions and sequence numbers, without any I/O: what makes a command on the wire
run exactly once (``docs/protocol.md``, "Exactly once").

Two small state machines, one for each end, in the manner of h11: they are told
what happened (a request numbered, a frame arrived, a reply encoded) and answer
what to do; they never touch a port or a clock, so a test can drive them through
millions of requests, wraps of the 16-bit sequence number and reconnections in
seconds.

- :class:`Numbering` (the driver's): hands out sequence numbers in order, modulo
  65536, and refuses a new one while the oldest request still in flight is
  :data:`WINDOW` - 1 numbers behind, so every retry stays inside the robot's window.
- :class:`Deduplicator` (the robot's): per *session* (the id a driver chooses once
  and sends in every ``HELLO``), it follows the newest sequence number heard and
  remembers the replies to the commands among the last :data:`WINDOW` numbers, of
  requests of every kind.  A command numbered inside the window that it has seen
  is answered from memory, never carried out again; one numbered behind the
  window is refused as :attr:`Arrival.TOO_OLD`, never carried out at all.  A
  ``HELLO`` of the same session keeps what it remembers (the driver coming back
  after an outage goes on numbering); one of another session forgets it.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from enum import Enum

from .framing import SEQ_MODULO

WINDOW = 4096
"""Sequence numbers (of requests of every kind) behind the newest one heard within
which the robot recognises a retry.  The driver never has a request in flight this
far behind its newest one; 16 times fewer than the numbers there are, so a number
coming round again after a wrap is far outside the window."""
HALF = SEQ_MODULO // 2


def ahead(seq: int, of: int) -> int:
    """How far ``seq`` is past ``of``, modulo 65536, as a number in -32768..32767."""
    return (seq - of + HALF) % SEQ_MODULO - HALF


class Numbering:
    """The driver's sequence numbers: in order from ``first``, modulo 65536.

    :meth:`take` numbers a new request (``None`` while the window is full: wait
    for :meth:`release` of the oldest); :meth:`release` says a request is no longer
    in flight (answered, or given up on)."""

    def __init__(self, first: int = 0, window: int = WINDOW) -> None:
        self._next = first % SEQ_MODULO
        self.window = window
        self._in_flight: OrderedDict[int, None] = OrderedDict()

    @property
    def in_flight(self) -> int:
        return len(self._in_flight)

    def take(self) -> int | None:
        """The next sequence number, or ``None`` if taking it would put the oldest
        request in flight outside the robot's window."""
        if self._in_flight:
            oldest = next(iter(self._in_flight))
            if (self._next - oldest) % SEQ_MODULO >= self.window:
                return None
        seq = self._next
        self._next = (seq + 1) % SEQ_MODULO
        self._in_flight[seq] = None
        return seq

    def release(self, seq: int) -> None:
        self._in_flight.pop(seq, None)


class Arrival(Enum):
    """What the robot does with a request that arrived."""

    NEW = "new"
    """Carry it out (and, for a command, :meth:`Deduplicator.answered` its reply)."""
    REPEAT = "repeat"
    """A command already answered: send the remembered reply again."""
    IN_PROGRESS = "in progress"
    """A command still being carried out: ignore the copy (its reply will come)."""
    TOO_OLD = "too old"
    """Numbered behind the window: refuse it, do not carry it out."""


@dataclass(frozen=True, slots=True)
class Receipt:
    arrival: Arrival
    reply: bytes | None = None
    """The remembered reply, for :attr:`Arrival.REPEAT`."""
    ticket: Ticket | None = None
    """For a new command: what to give :meth:`Deduplicator.answered` with its reply."""


Ticket = tuple[int, int]
"""A command's session (a count of new sessions) and unwrapped sequence number."""


@dataclass
class SessionStats:
    sessions: int = 0
    """``HELLO`` requests heard."""
    new_sessions: int = 0
    """``HELLO`` requests that opened a session of another id than the last."""
    repeats: int = 0
    """Commands that came again and were answered from memory or ignored."""
    too_old: int = 0
    """Requests refused as numbered behind the window."""


class Deduplicator:
    """The robot's memory of one session: call :meth:`hello` for each ``HELLO``,
    :meth:`receive` for each other request, :meth:`answered` with a command's reply.

    Sequence numbers are unwrapped into a count that does not wrap (the newest
    heard plus how far, modulo 65536, a number is ahead of it), so a number that
    comes round again after 65536 requests is a different request; memory is keyed
    by that count and holds only commands within :data:`WINDOW` of the newest.
    """

    def __init__(self, window: int = WINDOW) -> None:
        if not 0 < window <= HALF:
            raise ValueError(f"window must be 1..{HALF}, not {window}")
        self.window = window
        self.session: int | None = None
        self.stats = SessionStats()
        self._generation = 0  # new sessions opened
        self._newest: int | None = None  # unwrapped
        self._low = 0  # unwrapped; nothing below it is remembered
        self._memory: dict[int, bytes | None] = {}

    @property
    def generation(self) -> int:
        """How many sessions have been opened: a reply to a request of an older one
        is not sent (its driver is gone, and a new one must not take it for the
        answer to its own request of the same number)."""
        return self._generation

    @property
    def remembered(self) -> int:
        """Commands remembered (at most about :attr:`window`)."""
        return len(self._memory)

    def hello(self, session: int, seq: int) -> bool:
        """A ``HELLO`` of ``session`` numbered ``seq``; whether it opens a new session
        (another id than the last one's: forget everything)."""
        self.stats.sessions += 1
        new = session != self.session
        if new:
            self.stats.new_sessions += 1
            self.session = session
            self._generation += 1
            self._memory = {}
            self._newest = None
        self._place(seq)
        return new

    def receive(self, seq: int, command: bool) -> Receipt:
        """A request numbered ``seq`` arrived (``command``: it changes the robot, so
        it must not run twice; reads and pings may)."""
        at = self._place(seq)
        if at is None:
            self.stats.too_old += 1
            return Receipt(Arrival.TOO_OLD)
        if not command:
            return Receipt(Arrival.NEW)
        if at in self._memory:
            self.stats.repeats += 1
            reply = self._memory[at]
            return Receipt(Arrival.IN_PROGRESS if reply is None else Arrival.REPEAT, reply)
        self._memory[at] = None
        return Receipt(Arrival.NEW, ticket=(self._generation, at))

    def answered(self, ticket: Ticket, reply: bytes) -> None:
        """The reply to the command of ``ticket``, remembered if the command still is
        (not if a new session has started or the window has moved past it)."""
        generation, at = ticket
        if generation == self._generation and at in self._memory:
            self._memory[at] = reply

    def _place(self, seq: int) -> int | None:
        """``seq`` unwrapped, the newest moved on to it if it is ahead; ``None`` if it
        is behind the window."""
        if self._newest is None:
            self._newest, self._low = seq, seq - self.window + 1
            return seq
        at = self._newest + ahead(seq, self._newest % SEQ_MODULO)
        if at > self._newest:
            self._newest = at
            self._forget_before(at - self.window + 1)
        elif at <= self._newest - self.window:
            return None
        return at

    def _forget_before(self, low: int) -> None:
        """Forget every command numbered below ``low``: each number once, by number
        (so memory never holds more than the window, whatever order commands came
        in), or by one pass over memory when that is shorter."""
        if low <= self._low:
            return
        if low - self._low > len(self._memory):
            self._memory = {at: r for at, r in self._memory.items() if at >= low}
        else:
            for at in range(self._low, low):
                self._memory.pop(at, None)
        self._low = low
