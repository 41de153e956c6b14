"""The arbitration core: the server's rules as a state machine, with no event loop.

:class:`Arbitration` holds everything the server decides with (the clients, the
pending submissions, the locks, the emergency exits, the history, who has control)
and changes it only through its methods, each given the time ``now``.  It never
awaits, never touches a robot and never builds a pydantic record: what each event
produces (verdicts, decisions, notices) it appends to :attr:`Arbitration.outbox`
as plain objects, and the asyncio shell (:mod:`commanding_sensors.server`) drains
the outbox, resolves futures, logs and publishes.  So the rules can be driven and
tested here alone, h11-style::

    core = Arbitration(ServerConfig())
    core.start()
    nav = core.connect("nav", 9, now=0.0)
    pending = core.submit(nav, Command.go_forward(0.3), None, now=0.0)
    winner = core.decide(core.take(), now=0.0)        # -> pending
    core.executed(Outcome.ACCEPTED, "", now=0.0)      # the robot took it
    [out.outcome for out in core.drain() if isinstance(out, Answer)]  # [accepted]

The rules of one decision are :func:`~commanding_sensors.decision.decide`'s.

Streams (twist_mux's rule, per client)
--------------------------------------
A client connected with a *control hold* (``hold`` seconds > 0) keeps control
while it streams: for ``hold`` seconds after each of its accepted commands, every
command of lower priority from another client is rejected (at ``submit``, or at
its decision if the hold began after it was submitted), its verdict naming the
holder's last executed command.  The hold ends when that time is up, when its
client disconnects or calls :meth:`Arbitration.release`, or when a command
submitted with ``release=True`` is answered.  A *heartbeat lock* (a lock with a
``timeout``) is engaged whenever its owner has not renewed it within its timeout.

Both are about time passing, and the core reads no clock: every event first
catches up with the time it is given (:meth:`Arbitration.tick`), and the shell
calls ``tick`` itself at :attr:`Arbitration.next_deadline` so that a hold's end
or a lock's engaging is announced on time even when nothing else happens.  With no
holds and no heartbeat locks ``next_deadline`` is infinite and nothing of this
runs: the paper's rule (decide among commands that arrive together) is unchanged.
"""

from __future__ import annotations

import math
import random
from collections import deque
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from .commands import Command, Outcome, Priority
from .decision import Choice, decide, refuses
from .errors import CommandingSensorsError
from .robot import CommandOutOfLimits

__all__ = [
    "Answer",
    "Arbitration",
    "ClientDisconnected",
    "ClientEntry",
    "ClientLimitExceeded",
    "ClientSettings",
    "DecisionData",
    "ExitEntry",
    "LockEntry",
    "LockError",
    "NoticeData",
    "NoticeEvent",
    "Pending",
    "ServerConfig",
    "ServerStopped",
    "UnknownClient",
]


class ServerStopped(CommandingSensorsError, RuntimeError):
    """The server is not running (not started yet, or stopped): nothing can be submitted."""


class ClientDisconnected(CommandingSensorsError, RuntimeError):
    """This client was disconnected from the server."""


class ClientLimitExceeded(CommandOutOfLimits):
    """A command is over its client's own limit (``max_speed``, ``max_turn_rate``)
    and the client was connected without ``clamp``; the message names the field,
    the value and the limit."""


class LockError(CommandingSensorsError, RuntimeError):
    """A lock cannot do that: renewing a lock that has no timeout, or one released."""


class UnknownClient(CommandingSensorsError, KeyError):
    """No client of that name is connected."""

    def __str__(self) -> str:
        return f"no client named {self.args[0]!r} is connected"


class ServerConfig(BaseModel):
    """The server's settings; every field has a sane default."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, strict=True)

    history_size: int = Field(1000, ge=1, description="decisions kept in server.history")
    settle_turns: int = Field(
        0,
        ge=0,
        description="quiet event-loop turns to wait before deciding (0: decide the "
        "commands of one turn together, in the next)",
    )
    settle_max_turns: int = Field(
        4, ge=1, description="turns after which it decides even if submissions keep coming"
    )
    decision_window: float = Field(0.0, ge=0.0, description="seconds to collect before deciding")
    hold_timeout: float = Field(0.05, gt=0.0, description="longest wait for open holds (s)")
    idle_after: float = Field(1.0, gt=0.0, description="no accepted command this long: idle")
    deadman: float | None = Field(
        2.0, gt=0.0, description="robot moving and nothing accepted this long: stop it"
    )
    default_ttl: float | None = Field(None, gt=0.0, description="ttl of commands without one")
    shutdown_timeout: float = Field(1.0, gt=0.0, description="wait for an in-flight execute")
    execute_timeout: float = Field(
        2.0, gt=0.0, description="longest robot.execute(); past it the command failed"
    )
    stop_timeout: float = Field(0.5, gt=0.0, description="longest robot.stop() (s)")
    read_timeout: float = Field(1.0, gt=0.0, description="longest robot.read_state() (s)")
    decision_keep: int = Field(
        32, ge=0, description="submissions of each kind a Decision record lists (memory bound)"
    )
    seed: int = Field(0, description="seed of the tie-break between equal priorities")
    default_hold: float = Field(
        0.0,
        ge=0.0,
        description="control hold (s) of clients connected without one; 0: the paper's rule",
    )
    subscriber_queue: int = Field(10_000, ge=1, description="records buffered per subscriber")


NoticeEvent = Literal[
    "start",
    "stop",
    "connect",
    "disconnect",
    "priority",
    "control",
    "idle",
    "lock",
    "unlock",
    "emergency",
    "release",
    "deadman",
    "crash",
    "stop-failed",
    "hold",
    "hold-end",
]


class _PriorityArg(BaseModel):
    priority: Priority


class _NameArg(BaseModel):
    name: str = Field(min_length=1)


def valid_priority(priority: int) -> int:
    """``priority`` if it is a whole number from 1 to 10; else a ValidationError
    that names the field and the value."""
    if type(priority) is int and 1 <= priority <= 10:
        return priority
    return _PriorityArg(priority=priority).priority


class ClientSettings(BaseModel):
    """How a client is arbitrated besides its priority (validated at ``connect``).

    ``hold``: seconds it keeps control after each accepted command (0: none, the
    paper's rule; ``math.inf``: until it releases or disconnects).  ``max_speed``
    (m/s) bounds ``speed`` and ``|linear|``, ``max_turn_rate`` (rad/s) bounds
    ``|angular|`` of its commands; ``clamp``: bring a command over a limit down to
    it (the verdict says ``clamped``) instead of refusing it at ``submit``."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True)

    hold: float = Field(0.0, ge=0.0, allow_inf_nan=True)
    max_speed: float | None = Field(None, gt=0.0, allow_inf_nan=False)
    max_turn_rate: float | None = Field(None, gt=0.0, allow_inf_nan=False)
    clamp: bool = False


class _TimeoutArg(BaseModel):
    timeout: float = Field(gt=0.0, allow_inf_nan=False, strict=True)


def valid_name(name: str) -> str:
    """``name`` if it is a non-empty string; else a ValidationError naming it."""
    return _NameArg(name=name).name


# ---------------------------------------------------------------------- plain state


class ClientEntry:
    """A connected client as the core knows it.

    Its control hold is active while ``now < held_until``; ``hold_priority`` is the
    priority of the command that renewed it last, ``last_accepted`` that command
    (what a command the hold rejects is told was executed)."""

    __slots__ = (
        "accepted",
        "clamp",
        "connected",
        "held_until",
        "hold",
        "hold_priority",
        "id",
        "last_accepted",
        "limited",
        "max_speed",
        "max_turn_rate",
        "name",
        "priority",
        "rejected",
    )

    def __init__(
        self, name: str, id: int, priority: int, settings: ClientSettings | None = None
    ) -> None:
        settings = settings if settings is not None else _NO_SETTINGS
        self.name = name
        self.id = id
        self.priority = priority
        self.connected = True
        self.accepted = 0
        self.rejected = 0
        self.hold = settings.hold
        self.held_until = -math.inf
        self.hold_priority = priority
        self.last_accepted: Pending | None = None
        self.max_speed = settings.max_speed
        self.max_turn_rate = settings.max_turn_rate
        self.clamp = settings.clamp
        self.limited = self.max_speed is not None or self.max_turn_rate is not None


_NO_SETTINGS = ClientSettings()


class Pending:
    """A submitted command waiting for its verdict.  ``token`` is the shell's (the
    future its submitter awaits); the core only carries it.  ``clamped``: the
    command was brought down to its client's limits; ``release``: its answer ends
    its client's control hold."""

    __slots__ = (
        "answered",
        "clamped",
        "client",
        "command",
        "id",
        "priority",
        "release",
        "submitted_at",
        "token",
    )

    def __init__(
        self,
        id: int,
        client: ClientEntry,
        priority: int,
        command: Command,
        submitted_at: float,
        token: Any,
        clamped: bool = False,
        release: bool = False,
    ) -> None:
        self.id = id
        self.client = client
        self.priority = priority
        self.command = command
        self.submitted_at = submitted_at
        self.token = token
        self.answered = False
        self.clamped = clamped
        self.release = release


class LockEntry:
    """A lock: while engaged, refuses every command of lower priority than
    ``priority``.  A plain lock (``timeout`` None) is engaged until released; a
    heartbeat lock is engaged whenever it was not renewed within ``timeout``
    (renewed last until ``until``)."""

    __slots__ = ("engaged", "owner", "priority", "released", "timeout", "until")

    def __init__(self, priority: int, owner: str, timeout: float | None = None) -> None:
        self.priority = priority
        self.owner = owner
        self.engaged = True
        self.released = False
        self.timeout = timeout
        self.until = -math.inf


class ExitEntry:
    """An emergency exit's state."""

    __slots__ = ("count", "name", "reason", "triggered")

    def __init__(self, name: str) -> None:
        self.name = name
        self.triggered = False
        self.reason = ""
        self.count = 0


# ---------------------------------------------------------------------- outputs


class Answer:
    """A verdict, as the core gives it: ``pending`` answered with ``outcome``.
    ``executed`` is the winner of its decision (``None`` when nothing ran)."""

    __slots__ = ("decision", "executed", "outcome", "pending", "reason", "time")

    def __init__(
        self,
        pending: Pending,
        outcome: Outcome,
        time: float,
        decision: int | None,
        executed: Pending | None,
        reason: str,
    ) -> None:
        self.pending = pending
        self.outcome = outcome
        self.time = time
        self.decision = decision
        self.executed = executed
        self.reason = reason


class DecisionData:
    """One decision: its winner (if any), and at most ``decision_keep`` of each kind
    of the others; ``omitted`` counts the ones not kept.  ``record`` is the shell's
    pydantic record of it, built once when first needed."""

    __slots__ = (
        "expired",
        "id",
        "losers",
        "omitted",
        "outcome",
        "record",
        "refused",
        "time",
        "winner",
    )

    def __init__(
        self,
        id: int,
        time: float,
        outcome: Outcome | None,
        losers: list[Pending],
        expired: list[Pending],
        refused: list[Pending],
        omitted: int,
        winner: Pending | None,
    ) -> None:
        self.id = id
        self.time = time
        self.outcome = outcome
        self.losers = losers
        self.expired = expired
        self.refused = refused
        self.omitted = omitted
        self.winner = winner
        self.record: object = None


class NoticeData:
    """Something the server announces besides verdicts and decisions."""

    __slots__ = ("client", "detail", "event", "time")

    def __init__(self, time: float, event: NoticeEvent, client: str | None, detail: str) -> None:
        self.time = time
        self.event = event
        self.client = client
        self.detail = detail


Output = Answer | DecisionData | NoticeData


class _Open:
    """The decision in progress: its number, its choice and its winner."""

    __slots__ = ("choice", "executing", "id", "masked", "time")

    def __init__(self, id: int, time: float, choice: Choice[Pending]) -> None:
        self.id = id
        self.time = time
        self.choice = choice
        self.executing = False
        self.masked: list[Pending] | None = None  # rejected by a control hold, answered


# ---------------------------------------------------------------------- the core


class Arbitration:
    """The server's state and rules (see the module's docstring)."""

    def __init__(self, config: ServerConfig) -> None:
        self.config = config
        self.outbox: list[Output] = []
        self.accepting = False
        self.stopping = False
        self.clients: dict[str, ClientEntry] = {}
        self.pending: dict[int, Pending] = {}  # by id, in submission order
        self.arrivals = 0
        self.locks: list[LockEntry] = []
        self.exits: dict[str, ExitEntry] = {}
        self.lock_priority: int | None = None  # the highest lock engaged
        self.triggered = 0  # how many emergency exits are triggered
        self.emergency_epoch = 0  # raised by every trigger
        self.history: deque[DecisionData] = deque(maxlen=config.history_size)
        self.control: ClientEntry | None = None
        self.control_since = 0.0
        self.last_accept: float | None = None
        self.accept_count = 0
        self.verdict_counts: dict[Outcome, int] = dict.fromkeys(Outcome, 0)
        self.holders: list[ClientEntry] = []  # clients whose control hold is active
        self.holder: ClientEntry | None = None  # the highest of them
        self.hold_priority: int | None = None  # its hold's priority
        self.heartbeats: list[LockEntry] = []  # heartbeat locks not released
        self.next_deadline = math.inf  # the next hold's end or heartbeat's lapse
        self._rng = random.Random(config.seed)
        self._next_client_id = 1
        self._next_command_id = 1
        self._next_decision_id = 1
        self._open: _Open | None = None

    # ------------------------------------------------------------------ outputs

    def drain(self) -> list[Output]:
        """What the events since the last drain produced, in order."""
        out, self.outbox = self.outbox, []
        return out

    def _notice(self, now: float, event: NoticeEvent, client: str | None, detail: str) -> None:
        self.outbox.append(NoticeData(now, event, client, detail))

    def _answer(
        self,
        pending: Pending,
        outcome: Outcome,
        now: float,
        decision: int | None,
        executed: Pending | None,
        reason: str,
    ) -> None:
        if pending.answered:
            raise AssertionError(f"command {pending.id} answered twice")
        pending.answered = True
        self.verdict_counts[outcome] += 1
        if outcome is Outcome.ACCEPTED:
            pending.client.accepted += 1
        elif outcome is Outcome.REJECTED:
            pending.client.rejected += 1
        self.outbox.append(Answer(pending, outcome, now, decision, executed, reason))
        if pending.release:
            self.release(pending.client, now)

    # ------------------------------------------------------------------ lifecycle

    def start(self, now: float = 0.0) -> None:
        self.accepting = True
        self._notice(now, "start", None, "")

    def shut(self, now: float, why: str) -> None:
        """Take no more, and refuse everything pending with ``why``."""
        self.accepting = False
        self.stopping = True
        self._refuse_all(now, why)

    def halt(self, now: float, why: str) -> None:
        """Take no more (the shell cannot decide any longer), refusing what is pending."""
        self.accepting = False
        self._refuse_all(now, why)

    def _refuse_all(self, now: float, why: str) -> None:
        for pending in self.take():
            self._answer(pending, Outcome.REFUSED, now, None, None, why)

    # ------------------------------------------------------------------ clients

    def connect(
        self, name: str, priority: int, now: float, settings: ClientSettings | None = None
    ) -> ClientEntry:
        """A new client; ``settings`` (hold, limits) default to no limits and the
        server's ``default_hold``."""
        name, priority = valid_name(name), valid_priority(priority)
        if settings is None:
            settings = ClientSettings(hold=self.config.default_hold)
        elif not isinstance(settings, ClientSettings):
            raise TypeError(f"settings: expected ClientSettings, got {settings!r}")
        if self.stopping:
            raise ServerStopped("the server has stopped")
        if name in self.clients:
            raise ValueError(f"name: a client named {name!r} is already connected")
        entry = ClientEntry(name, self._next_client_id, priority, settings)
        self._next_client_id += 1
        self.clients[name] = entry
        detail = f"client {entry.id}, priority {priority}"
        if entry.hold:
            detail += f", hold {entry.hold:g} s"
        self._notice(now, "connect", name, detail)
        return entry

    def client(self, name: str) -> ClientEntry:
        try:
            return self.clients[name]
        except KeyError:
            raise UnknownClient(name) from None

    def set_priority(self, name: str, priority: int, now: float) -> None:
        priority = valid_priority(priority)
        self.client(name).priority = priority
        self._notice(now, "priority", name, str(priority))

    def disconnect(self, entry: ClientEntry, now: float) -> None:
        if not entry.connected:
            return
        entry.connected = False
        self.clients.pop(entry.name, None)
        for pending in [p for p in self.pending.values() if p.client is entry]:
            del self.pending[pending.id]
            self._answer(pending, Outcome.REFUSED, now, None, None, "its client disconnected")
        self._end_hold(entry, now, "its client disconnected")
        self._notice(now, "disconnect", entry.name, "")

    def crashed(self, entry: ClientEntry, error: str, now: float) -> None:
        """A client's task raised (it is disconnected next)."""
        self._notice(now, "crash", entry.name, error)

    def crashed_server(self, error: str, now: float) -> None:
        self._notice(now, "crash", None, error)

    # ------------------------------------------------------------------ submissions

    def submit(
        self,
        entry: ClientEntry,
        command: Command,
        priority: int | None,
        now: float,
        token: object = None,
        *,
        clamped: bool = False,
        release: bool = False,
    ) -> Pending:
        """Take ``command``; it is pending, or (locked out, or below a control
        hold) answered at once.  ``clamped``: :meth:`limit` brought it down to its
        client's limits; ``release``: its answer ends its client's control hold."""
        if not isinstance(command, Command):
            raise TypeError(f"command: expected a Command, got {command!r}")
        priority = entry.priority if priority is None else valid_priority(priority)
        if not self.accepting:
            raise ServerStopped("the server is not running; nothing can be submitted")
        if not entry.connected:
            raise ClientDisconnected(f"client {entry.name!r} is disconnected")
        if now >= self.next_deadline:
            self.tick(now)
        pending = Pending(
            self._next_command_id, entry, priority, command, now, token, clamped, release
        )
        self._next_command_id += 1
        if (self.lock_priority is not None or self.triggered) and refuses(
            command, priority, self.lock_priority, self.triggered > 0
        ):
            self._answer(pending, Outcome.REFUSED, now, None, None, self.refusal_reason())
        elif self.hold_priority is not None and (holder := self._held_by(pending)):
            self._answer_held(pending, holder, now, None)
        else:
            self.pending[pending.id] = pending
            self.arrivals += 1
        return pending

    def limit(self, entry: ClientEntry, command: Command) -> tuple[Command, bool]:
        """``command`` within its client's limits, and whether it had to be clamped:
        over a limit it is brought down to it if the client clamps, else
        :class:`ClientLimitExceeded` names the field, the value and the limit."""
        changes: dict[str, float] = {}
        if entry.max_speed is not None:
            top = entry.max_speed
            if command.speed is not None and command.speed > top:
                changes["speed"] = self._over(entry, command, "speed", command.speed, top, "m/s")
            if command.linear is not None and abs(command.linear) > top:
                over = self._over(entry, command, "linear", command.linear, top, "m/s")
                changes["linear"] = math.copysign(over, command.linear)
        if entry.max_turn_rate is not None and command.angular is not None:
            top = entry.max_turn_rate
            if abs(command.angular) > top:
                over = self._over(entry, command, "angular", command.angular, top, "rad/s")
                changes["angular"] = math.copysign(over, command.angular)
        if not changes:
            return command, False
        # the clamped values lie within the fields' constraints: no validation to redo
        return command.model_copy(update=changes), True

    @staticmethod
    def _over(
        entry: ClientEntry, command: Command, field: str, value: float, top: float, unit: str
    ) -> float:
        if not entry.clamp:
            setting = "max_speed" if unit == "m/s" else "max_turn_rate"
            raise ClientLimitExceeded(
                f"{command.name} {field} = {value!r}: client {entry.name!r} may go at most "
                f"{top:g} {unit} ({setting}={top:g})"
            )
        return top

    def withdraw(self, pending: Pending, now: float) -> None:
        """Its submitter gave up: if it is still pending (its decision has not
        begun) it is withdrawn, never executed; else nothing changes."""
        if self.pending.pop(pending.id, None) is not None:
            self._answer(
                pending, Outcome.WITHDRAWN, now, None, None, "its submitter stopped waiting"
            )

    def take(self) -> list[Pending]:
        """Everything pending, which is pending no more (a decision's batch)."""
        taken = list(self.pending.values())
        self.pending.clear()
        return taken

    # ------------------------------------------------------------------ decisions

    def decide(self, batch: list[Pending], now: float) -> Pending | None:
        """Decide among ``batch``: expired and refused commands are answered now;
        the winner (returned) is for the shell to execute, then to report by
        :meth:`executed` (or :meth:`abandon`), which answers it and the losers."""
        if self._open is not None:
            raise AssertionError("a decision is already open")
        if now >= self.next_deadline:
            self.tick(now)
        masked: list[tuple[Pending, ClientEntry]] = []
        if self.hold_priority is not None:  # a hold that began after they were submitted
            masked = [(p, h) for p in batch if (h := self._held_by(p))]
            if masked:
                batch = [p for p in batch if not self._held_by(p)]
        choice = decide(
            batch,
            now=now,
            lock=self.lock_priority,
            emergency=self.triggered > 0,
            rng=self._rng,
            default_ttl=self.config.default_ttl,
        )
        decision = self._open = _Open(self._next_decision_id, now, choice)
        self._next_decision_id += 1
        for pending, holder in masked:
            self._answer_held(pending, holder, now, decision.id)
        if masked:
            decision.masked = [pending for pending, _ in masked]
        for pending in choice.expired:
            self._answer(pending, Outcome.EXPIRED, now, decision.id, None, "older than its ttl")
        if choice.refused:
            reason = self.refusal_reason()
            for pending in choice.refused:
                self._answer(pending, Outcome.REFUSED, now, decision.id, None, reason)
        if choice.winner is None:
            self._close(None)
        else:
            decision.executing = True
        return choice.winner

    def executed(self, outcome: Outcome, reason: str, now: float) -> None:
        """The robot took the winner (``accepted``) or did not (``failed``)."""
        decision = self._open
        if decision is None or decision.choice.winner is None:
            raise AssertionError("no decision is executing")
        if now >= self.next_deadline:
            self.tick(now)
        decision.executing = False
        winner = decision.choice.winner
        if outcome is Outcome.ACCEPTED:
            self._accepted(winner, now)
        self._answer(winner, outcome, now, decision.id, winner, reason)
        rejected = decision.choice.rejected
        if rejected:
            lost = f"lost to {winner.command.name} from {winner.client.id}"
            if outcome is not Outcome.ACCEPTED:
                lost += f", which {outcome}"
            # _answer's work for each loser, in one loop (a flood's decisions have many)
            append, number, lose = self.outbox.append, decision.id, Outcome.REJECTED
            for pending in rejected:
                if pending.answered:
                    raise AssertionError(f"command {pending.id} answered twice")
                pending.answered = True
                pending.client.rejected += 1
                append(Answer(pending, lose, now, number, winner, lost))
                if pending.release:
                    self.release(pending.client, now)
            self.verdict_counts[lose] += len(rejected)
        self._close(outcome)

    def abandon(self, why: str, now: float) -> None:
        """The decision in progress cannot finish (the server is stopping, or failed):
        every command of it still unanswered is answered, the executing winner
        ``failed`` and the others ``refused``, with ``why``."""
        decision = self._open
        if decision is None:
            return
        choice = decision.choice
        if choice.winner is not None and not choice.winner.answered:
            outcome = Outcome.FAILED if decision.executing else Outcome.REFUSED
            self._answer(choice.winner, outcome, now, decision.id, None, why)
        for pending in (*choice.rejected, *choice.expired, *choice.refused):
            if not pending.answered:
                self._answer(pending, Outcome.REFUSED, now, decision.id, None, why)
        self._open = None

    @property
    def executing(self) -> Pending | None:
        """The winner being executed, if any."""
        decision = self._open
        return decision.choice.winner if decision is not None and decision.executing else None

    def _close(self, outcome: Outcome | None) -> None:
        decision = self._open
        assert decision is not None
        self._open = None
        choice, keep = decision.choice, self.config.decision_keep
        losers, expired, refused = choice.rejected, choice.expired, choice.refused
        if decision.masked:
            losers = sorted(decision.masked + losers, key=_submitted)
        omitted = 0
        if len(losers) > keep or len(expired) > keep or len(refused) > keep:
            omitted = len(losers) + len(expired) + len(refused)
            losers, expired, refused = losers[:keep], expired[:keep], refused[:keep]
            omitted -= len(losers) + len(expired) + len(refused)
        # (the lists are the choice's own: it ends with this decision, so they are not copied)
        data = DecisionData(
            decision.id, decision.time, outcome, losers, expired, refused, omitted, choice.winner
        )
        self.history.append(data)
        self.outbox.append(data)

    @property
    def decision_count(self) -> int:
        return self._next_decision_id - 1 - (self._open is not None)

    # ------------------------------------------------------------------ control

    def _accepted(self, winner: Pending, now: float) -> None:
        entry = winner.client
        self.last_accept = now
        self.accept_count += 1
        if self.control is not entry:
            self.control = entry
            self.control_since = now
            self._notice(now, "control", entry.name, f"client {entry.id}")
        if entry.hold and not winner.release:
            self._renew_hold(winner, now)

    # ------------------------------------------------------------------ control holds

    def _held_by(self, pending: Pending) -> ClientEntry | None:
        """The client whose control hold rejects ``pending``: the highest of the
        active holds of other clients that are above its priority, if any."""
        hold, holder = self.hold_priority, self.holder
        if hold is None or pending.priority <= hold:
            return None
        if pending.client is not holder:
            return holder
        others = [h for h in self.holders if h is not holder and h.hold_priority < pending.priority]
        return min(others, key=_hold_priority, default=None)

    def _answer_held(
        self, pending: Pending, holder: ClientEntry, now: float, decision: int | None
    ) -> None:
        assert holder.last_accepted is not None
        last = holder.last_accepted
        self._answer(
            pending,
            Outcome.REJECTED,
            now,
            decision,
            last,
            f"held by {holder.name} (client {holder.id}): lost to {last.command.name} "
            f"from {holder.id}",
        )

    def _renew_hold(self, winner: Pending, now: float) -> None:
        entry = winner.client
        entry.held_until = now + entry.hold
        entry.hold_priority = winner.priority
        entry.last_accepted = winner
        if entry not in self.holders:
            self.holders.append(entry)
            self._notice(
                now, "hold", entry.name, f"for {entry.hold:g} s at priority {winner.priority}"
            )
        self._holds_changed()

    def release(self, entry: ClientEntry, now: float) -> None:
        """``entry`` lets its control hold go now (if it has one active)."""
        self._end_hold(entry, now, "released")

    def _end_hold(self, entry: ClientEntry, now: float, why: str) -> None:
        if entry in self.holders:
            self.holders.remove(entry)
            entry.held_until = -math.inf
            entry.last_accepted = None
            self._notice(now, "hold-end", entry.name, why)
            self._holds_changed()

    def _holds_changed(self) -> None:
        """The highest active hold (the first of equals: the one held longest)."""
        holder = min(self.holders, key=_hold_priority, default=None)
        self.holder = holder
        self.hold_priority = holder.hold_priority if holder is not None else None
        self._deadline()

    def _deadline(self) -> None:
        self.next_deadline = min(
            min((e.held_until for e in self.holders), default=math.inf),
            min((lock.until for lock in self.heartbeats if not lock.engaged), default=math.inf),
        )

    def tick(self, now: float) -> None:
        """Time has come to ``now``: control holds whose time is up end, heartbeat
        locks not renewed in time engage (refusing what they must)."""
        if now < self.next_deadline:
            return
        for entry in [e for e in self.holders if e.held_until <= now]:
            self._end_hold(entry, now, f"no command accepted for {entry.hold:g} s")
        lapsed = [lock for lock in self.heartbeats if not lock.engaged and lock.until <= now]
        for lock in lapsed:
            lock.engaged = True
            self.locks.append(lock)
            self._notice(
                now,
                "lock",
                lock.owner or None,
                f"priority {lock.priority}: not renewed within {lock.timeout:g} s",
            )
        if lapsed:
            self._locks_changed()
            self._refuse_pending(now)
        self._deadline()

    def go_idle(self, now: float) -> None:
        """Nobody has control any more (nothing accepted for ``idle_after``)."""
        if self.control is not None and self.last_accept is not None:
            self.control = None
            quiet = now - self.last_accept
            self._notice(now, "idle", None, f"no command accepted for {quiet:.2f} s")

    def deadman(self, quiet: float, now: float) -> None:
        self._notice(now, "deadman", None, f"nothing accepted for {quiet:.2f} s")

    def stop_failed(self, who: str | None, detail: str, now: float) -> None:
        self._notice(now, "stop-failed", who, detail)

    def stopped(self, now: float) -> None:
        """The server has stopped (the last thing it announces)."""
        self._notice(now, "stop", None, "")

    # ------------------------------------------------------------------ locks, exits

    def lock(
        self, priority: int, owner: str, now: float, timeout: float | None = None
    ) -> LockEntry:
        """A lock, engaged now.  With a ``timeout`` it is a heartbeat lock: engaged
        until :meth:`renew` and again whenever not renewed within ``timeout``."""
        priority = valid_priority(priority)
        if timeout is not None:
            timeout = _TimeoutArg(timeout=timeout).timeout
        if now >= self.next_deadline:
            self.tick(now)
        entry = LockEntry(priority, owner, timeout)
        self.locks.append(entry)
        if timeout is not None:
            self.heartbeats.append(entry)
        self._locks_changed()
        detail = f"priority {entry.priority}"
        if timeout is not None:
            detail += f", heartbeat {timeout:g} s"
        self._notice(now, "lock", owner or None, detail)
        self._refuse_pending(now)
        return entry

    def renew(self, entry: LockEntry, now: float) -> None:
        """The heartbeat of a heartbeat lock: it is released until ``now + timeout``."""
        if entry.timeout is None:
            raise LockError(f"the lock at priority {entry.priority} has no timeout to renew")
        if entry.released:
            raise LockError(f"the lock at priority {entry.priority} was released")
        if now >= self.next_deadline:
            self.tick(now)
        entry.until = now + entry.timeout
        if entry.engaged:
            entry.engaged = False
            self.locks.remove(entry)
            self._locks_changed()
            self._notice(now, "unlock", entry.owner or None, f"priority {entry.priority}: renewed")
        self._deadline()

    def unlock(self, entry: LockEntry, now: float) -> None:
        """Release ``entry`` for good (a heartbeat lock then never engages again)."""
        if entry.released:
            return
        entry.released = True
        if entry.timeout is not None:
            self.heartbeats.remove(entry)
            self._deadline()
        if entry.engaged:
            entry.engaged = False
            self.locks.remove(entry)
            self._locks_changed()
            self._notice(now, "unlock", entry.owner or None, f"priority {entry.priority}")

    def exit(self, name: str) -> ExitEntry:
        name = valid_name(name)
        if name not in self.exits:
            self.exits[name] = ExitEntry(name)
        return self.exits[name]

    def raise_emergency(self, entry: ExitEntry) -> None:
        """The part of a trigger that comes before the robot's stop: O(1)."""
        if not entry.triggered:
            entry.triggered = True
            self.triggered += 1
        self.emergency_epoch += 1

    def emergency_raised(self, entry: ExitEntry, reason: str, stopped: bool, now: float) -> None:
        """The rest of a trigger, once the stop was called (``stopped``: it worked)."""
        entry.reason = reason
        entry.count += 1
        self._notice(now, "emergency", entry.name, reason)
        if not stopped:
            self._notice(now, "stop-failed", entry.name, "the emergency stop failed")
        self._refuse_pending(now)

    def release_emergency(self, entry: ExitEntry, now: float) -> None:
        if entry.triggered:
            entry.triggered = False
            self._locks_changed()
            self._notice(now, "release", entry.name, "")

    @property
    def emergency(self) -> bool:
        return self.triggered > 0

    def refusal_reason(self) -> str:
        if self.triggered:
            names = [e.name for e in self.exits.values() if e.triggered]
            return f"emergency exit engaged: {', '.join(names)}"
        return f"locked at priority {self.lock_priority}"

    def _locks_changed(self) -> None:
        self.lock_priority = min((lock.priority for lock in self.locks), default=None)
        self.triggered = sum(exit.triggered for exit in self.exits.values())

    def _refuse_pending(self, now: float) -> None:
        lock, emergency = self.lock_priority, self.triggered > 0
        refused = [
            p for p in self.pending.values() if refuses(p.command, p.priority, lock, emergency)
        ]
        if not refused:
            return
        reason = self.refusal_reason()
        for pending in refused:
            del self.pending[pending.id]
            self._answer(pending, Outcome.REFUSED, now, None, None, reason)


def _submitted(pending: Pending) -> int:
    return pending.id


def _hold_priority(entry: ClientEntry) -> int:
    return entry.hold_priority
