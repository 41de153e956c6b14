"""The server (the paper's multiplexer): one arbiter task between many clients and
one low-level controller.

::

    async with Server(robot) as server:
        nav = server.connect("navigator", priority=9)
        verdict = await nav.submit(Command.go_forward(speed=0.3))

How commands that arrive together are decided together
-------------------------------------------------------
A submission appends to the pending list and wakes the arbiter, which runs in the
next turn of the event loop: every command submitted in the same turn (clients
woken by the same event, the same sensor reading, run in the same turn) is pending
by then, and they are decided together.  Before deciding, the arbiter waits
further only if asked to:

1. if ``decision_window`` > 0 it first waits that many seconds;
2. with ``settle_turns`` > 0 it yields to the event loop (``asyncio.sleep(0)``)
   until that many consecutive turns pass with no new submission (at most
   ``settle_max_turns`` turns in all, so a steady stream cannot put a decision off
   for ever), for clients that take several turns to react;
3. while any *hold* is open (:meth:`Server.hold`) it waits for the holds to be
   released (at most ``hold_timeout``), then settles again.  The sensing task holds
   the server from publishing a reading until every subscriber has reacted to it,
   which ties decisions to the sensing cycle even for clients that take several
   turns of the loop to react.

Only then does it call :func:`~commanding_sensors.decision.decide` on everything
pending.  Commands that arrive while the winner is executing wait for the next
decision.

Streams: a client connected with ``hold=seconds`` keeps control while it streams
(twist_mux's rule): see :mod:`commanding_sensors.arbitration`.  The server keeps
one timer, at the core's next deadline (a hold's end, a heartbeat lock's lapse),
so that those are announced on time.

Every submitted command gets exactly one :class:`~commanding_sensors.commands.Verdict`:
from a decision, from a lock or emergency exit engaging while it was pending, from
its client disconnecting, from its submitter giving up, or from the server stopping.

The rules live in :mod:`commanding_sensors.arbitration`, a pure state machine; this
module is the asyncio shell around it: it owns the tasks, talks to the robot (every
call bounded in time), turns what the core produces into pydantic records, resolves
the submitters' futures, logs and publishes.  The handles clients hold are in
:mod:`commanding_sensors.handles`.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import math
import time
from collections.abc import AsyncIterator, Awaitable, Callable, Generator
from typing import Any, Literal, TypeVar, cast

from pydantic import BaseModel, ConfigDict

from .arbitration import (
    Answer,
    Arbitration,
    ClientDisconnected,
    ClientLimitExceeded,
    ClientSettings,
    DecisionData,
    LockError,
    NoticeData,
    NoticeEvent,
    Pending,
    ServerConfig,
    ServerStopped,
    UnknownClient,
    valid_name,
)
from .commands import Command, Outcome, Submission, Verdict
from .handles import Client, EmergencyExit, Hold, Lock, Subscription
from .robot import Motion, Robot, RobotError, RobotState

logger = logging.getLogger("commanding_sensors.server")

T = TypeVar("T")

__all__ = [
    "Client",
    "ClientDisconnected",
    "ClientLimitExceeded",
    "ClientSettings",
    "Control",
    "Decision",
    "EmergencyExit",
    "Hold",
    "Lock",
    "LockError",
    "Notice",
    "NoticeEvent",
    "Server",
    "ServerConfig",
    "ServerRecord",
    "ServerStopped",
    "Subscription",
    "UnknownClient",
]


class Decision(BaseModel):
    """One decision: when, what won (``None`` if nothing could), and what lost.

    ``losers``, ``expired`` and ``refused`` list at most ``decision_keep``
    submissions each (the first ones, in the order they were submitted), so that
    the history is bounded in bytes, not only in decisions; ``omitted`` counts the
    ones not listed.  Every one of them still got its own :class:`Verdict`.
    """

    model_config = ConfigDict(frozen=True)

    kind: Literal["decision"] = "decision"
    id: int
    time: float
    winner: Submission | None
    outcome: Outcome | None
    losers: tuple[Submission, ...]
    expired: tuple[Submission, ...] = ()
    refused: tuple[Submission, ...] = ()
    omitted: int = 0


class Control(BaseModel):
    """Who has control: the client whose command was accepted last, and since when.
    (A client with a control hold keeps it while it streams; ``hold`` and
    ``hold-end`` notices say when its hold begins and ends.)"""

    model_config = ConfigDict(frozen=True)

    client: str
    client_id: int
    since: float


class Notice(BaseModel):
    """Something the server announces besides verdicts and decisions."""

    model_config = ConfigDict(frozen=True)

    kind: Literal["notice"] = "notice"
    time: float
    event: NoticeEvent
    client: str | None = None
    detail: str = ""


ServerRecord = Verdict | Decision | Notice
"""What a subscription yields, in order: each verdict, then its decision; notices."""

ClientBehaviour = Callable[[Client], Awaitable[None]]


_set_attribute = object.__setattr__
Trusted = TypeVar("Trusted", Verdict, Submission)
_FIELDS: dict[type[BaseModel], frozenset[str]] = {
    model: frozenset(model.model_fields) for model in (Verdict, Submission)
}
_DEFAULTS: dict[type[BaseModel], dict[str, Any]] = {
    model: {n: f.default for n, f in model.model_fields.items() if not f.is_required()}
    for model in (Verdict, Submission)
}


def trusted(model: type[Trusted], values: dict[str, Any]) -> Trusted:
    """A :class:`Verdict` or :class:`Submission` made from values that were
    validated where they entered (the command at its construction, the priority at
    ``submit``) and that the core produced (ids, times, outcome, reason), so they
    are not validated again: the way pydantic's ``model_construct`` makes a model,
    without its generality (every field is given), at a third of a validated
    verdict's cost on the server's hot path.  ``tests/test_server_safety.py``
    checks that it equals the validated record and dumps the same JSON.  A field
    with a default may be left out, as in the validated model (the server's own
    calls give them all)."""
    fields = _FIELDS[model]
    given: set[str] | frozenset[str] = fields
    if values.keys() != fields:
        given, defaults = set(values), _DEFAULTS[model]
        if not given <= fields or not fields - given <= defaults.keys():
            raise AssertionError(
                f"a {model.__name__} needs exactly {sorted(fields)} (the defaults optional)"
            )
        values = {name: values.get(name, defaults.get(name)) for name in model.model_fields}
    return _record(model, values, set(given))


def _record(model: type[Trusted], values: dict[str, Any], fields_set: set[str]) -> Trusted:
    """The record itself: what :func:`trusted` makes once it has checked the
    fields, and what the server's hot path makes from a literal that names every
    field (``tests/test_server_safety.py`` checks those equal validated records)."""
    record = _new(model)
    _set_dict(record, values)
    _set_fields_set(record, fields_set)
    _set_extra(record, None)
    _set_private(record, None)
    return record


# A pydantic model's four instance slots, set through their descriptors (what
# object.__setattr__ finds for them, without the lookup) on the hot path.
_new = object.__new__
_set_dict = BaseModel.__dict__["__dict__"].__set__
_set_fields_set = BaseModel.__dict__["__pydantic_fields_set__"].__set__
_set_extra = BaseModel.__dict__["__pydantic_extra__"].__set__
_set_private = BaseModel.__dict__["__pydantic_private__"].__set__


_SUBMISSION_FIELDS = set(Submission.model_fields)
_VERDICT_FIELDS = set(Verdict.model_fields)


def _submission(pending: Pending) -> Submission:
    client = pending.client
    return _record(
        Submission,
        {
            "id": pending.id,
            "client": client.name,
            "client_id": client.id,
            "priority": pending.priority,
            "command": pending.command,
        },
        _SUBMISSION_FIELDS.copy(),
    )


class _Bound:
    """The rest of a call into the robot that waits, under a deadline.

    :meth:`Server._bounded` enters the call itself, in the awaiting task's step
    (nothing, not even a loop callback, comes before the robot's code runs); a call
    that finishes without waiting never gets here and no timer is ever made.  One
    that waits (``first`` is what it waits on) has its deadline armed now, and the
    rest of it is delegated as ``yield from`` would (the expansion of PEP 380:
    values sent and exceptions thrown in by the task go to the call).  When the
    deadline passes, the task is cancelled and ``fired`` says it was this bound's
    doing."""

    __slots__ = ("fired", "first", "limit", "steps", "task", "timer")

    def __init__(
        self, steps: Generator[Any, Any, Any], first: Any, task: asyncio.Task[Any], limit: float
    ) -> None:
        self.steps = steps
        self.first = first
        self.task = task
        self.limit = limit
        self.timer: asyncio.TimerHandle | None = None
        self.fired = False

    def __await__(self) -> Generator[Any, Any, Any]:
        steps, waiting_on, self.first = self.steps, self.first, None
        self.timer = asyncio.get_running_loop().call_later(self.limit, self._fire)
        while True:
            try:
                sent = yield waiting_on
            except GeneratorExit:
                steps.close()
                raise
            except BaseException as thrown:  # a cancellation, the task's only throw
                try:
                    waiting_on = steps.throw(thrown)
                except StopIteration as done:
                    return done.value
            else:
                try:
                    waiting_on = steps.send(sent)
                except StopIteration as done:
                    return done.value

    def disarm(self) -> None:
        if self.timer is not None:
            self.timer.cancel()

    def _fire(self) -> None:
        self.fired = True
        self.task.cancel()


def _enter(steps: Generator[Any, Any, Any], what: str) -> tuple[bool, Any]:
    """Run a call into the robot up to its first wait, in the caller's step
    (nothing, not even a loop callback, comes before the robot's code runs):
    ``(True, result)`` if it finished without waiting, else ``(False, what it
    waits on)``.  A ``CancelledError`` of its own (nobody cancelled the task) is a
    :class:`RobotError`."""
    try:
        return False, steps.send(None)  # the robot's code runs now
    except StopIteration as done:
        return True, done.value
    except asyncio.CancelledError:
        task = asyncio.current_task()
        if task is not None and task.cancelling() == 0:
            raise RobotError(f"robot.{what}() raised CancelledError of its own") from None
        raise


def _before_start() -> float:
    return 0.0


async def _uncancellable(task: asyncio.Future[Any]) -> bool:
    """Wait for ``task`` to finish even if we are cancelled meanwhile (it must be
    bounded in time itself); True if we were."""
    cancelled = False
    while not task.done():
        try:
            await asyncio.wait({task})
        except asyncio.CancelledError:
            cancelled = True
    return cancelled


class Server:
    """The multiplexer.  Use as ``async with Server(robot) as server:``.

    Entering starts the arbiter and the watchdog (idle and deadman); leaving refuses
    what is pending, lets an in-flight ``execute`` finish (at most
    ``shutdown_timeout``), ends every task it started and stops the robot.
    """

    def __init__(
        self,
        robot: Robot,
        config: ServerConfig | None = None,
        **settings: object,
    ) -> None:
        if not isinstance(robot, Robot):
            raise TypeError(f"robot: {robot!r} does not implement the Robot protocol")
        if config is not None and settings:
            raise TypeError("give either config or keyword settings, not both")
        self.robot = robot
        self.config = config if config is not None else ServerConfig.model_validate(settings)
        self._core = Arbitration(self.config)
        self._clients: dict[str, Client] = {}
        self._exits: dict[str, EmergencyExit] = {}
        self._waiter: asyncio.Future[None] | None = None  # the arbiter's, while it waits
        self._accepted_event = asyncio.Event()
        self._holds = 0
        self._holds_released = asyncio.Event()
        # A dict, not a set: records go to subscribers in the order they subscribed.
        self._subscriptions: dict[Subscription, None] = {}
        self._state: RobotState | None = None
        self._control: Control | None = None  # the last record :attr:`control` built
        self._failures = 0  # commands the robot failed since it last executed one
        self._tasks: asyncio.TaskGroup | None = None
        self._arbiter: asyncio.Task[None] | None = None
        self._watchdog: asyncio.Task[None] | None = None
        self._client_tasks: dict[asyncio.Task[None], None] = {}
        self._loop: asyncio.AbstractEventLoop  # set on entry
        self._timer: asyncio.TimerHandle | None = None  # at the core's next deadline
        self._timer_at = math.inf
        # The loop's clock once entered; before, 0 (a client connecting early).
        self._time: Callable[[], float] = _before_start

    # ------------------------------------------------------------------ lifecycle

    async def __aenter__(self) -> Server:
        if self._core.accepting or self._core.stopping:
            raise RuntimeError("a Server can be entered once")
        self._loop = asyncio.get_running_loop()
        # The loop's clock; asyncio's own is time.monotonic, called as it is (the
        # hot path reads it once per submission and twice per decision).
        plain = type(self._loop).time is asyncio.BaseEventLoop.time
        self._time = time.monotonic if plain else self._loop.time
        # The first state is read before anything starts, so that a cancelled (or
        # timed-out) entry leaves nothing running behind it.
        with contextlib.suppress(Exception):
            self._state = await self._bounded(
                self.robot.read_state(), self.config.read_timeout, "read_state"
            )
        self._tasks = asyncio.TaskGroup()
        await self._tasks.__aenter__()
        self._core.start(self._loop.time())
        self._arbiter = self._tasks.create_task(self._arbitrate(), name="server-arbiter")
        self._arbiter.add_done_callback(self._arbiter_ended)
        self._watchdog = self._tasks.create_task(self._watch(), name="server-watchdog")
        logger.info("Server starts as process 0")
        self._flush()
        return self

    async def __aexit__(self, exc_type: object, exc: object, tb: object) -> None:
        assert self._tasks is not None
        self._core.shut(self._loop.time(), "the server is stopping")
        self._flush()
        self._wake()
        cancelled = False  # cancelled on the way out: do the rest, then say so
        try:
            if self._arbiter is not None and not self._arbiter.done():
                try:
                    async with asyncio.timeout(self.config.shutdown_timeout):
                        await asyncio.shield(self._arbiter)
                except TimeoutError:
                    logger.warning("in-flight execute did not finish in time; cancelling it")
                except asyncio.CancelledError:
                    cancelled = True
                except Exception:
                    pass  # the task group re-raises it below
        finally:
            for task in [self._arbiter, self._watchdog, *self._client_tasks]:
                if task is not None:
                    task.cancel()
            try:
                # The body's own exception is not the task group's: passing it in
                # would come back wrapped in an ExceptionGroup.  Our tasks are
                # cancelled, so the group only waits for them and re-raises what
                # they raised.
                await self._tasks.__aexit__(None, None, None)
            except asyncio.CancelledError:
                cancelled = True
            finally:
                if self._timer is not None:
                    self._timer.cancel()
                    self._timer = None
                try:
                    # Whatever happened, the robot is stopped.  A second cancellation
                    # does not cut the stop short, and the stop itself is bounded by
                    # stop_timeout, so leaving takes bounded time even if it hangs.
                    stop = asyncio.ensure_future(self._robot_stop("server stopping"))
                    cancelled |= await _uncancellable(stop)
                    if not stop.result():
                        self._core.stop_failed(None, "the final stop failed", self._loop.time())
                        if exc is None and not cancelled:
                            raise RobotError(
                                "the server stopped but the robot did not take the stop "
                                "(see the log)"
                            )
                finally:
                    self._core.stopped(self._loop.time())
                    self._flush()
                    for subscription in list(self._subscriptions):
                        subscription.close()
        if cancelled:
            raise asyncio.CancelledError

    def _arbiter_ended(self, task: asyncio.Task[None]) -> None:
        """The arbiter survives every robot fault; should it end anyway (someone
        cancelled it), the server stops taking commands instead of leaving them
        unanswered, and the robot is stopped."""
        if self._core.stopping:
            return
        logger.critical("the arbiter ended while the server was running; it takes no more")
        now = self._loop.time()
        self._core.halt(now, "the server's arbiter ended")
        self._core.crashed_server("the arbiter ended", now)
        self._flush()
        if self._tasks is not None:
            with contextlib.suppress(RuntimeError):  # the task group is already ending
                self._tasks.create_task(self._robot_stop("the arbiter ended"))

    async def _bounded(self, call: Awaitable[T], limit: float, what: str) -> T:
        """Await a call into the robot for at most ``limit`` seconds.

        A call that does not answer in time, or that raises ``CancelledError`` of
        its own (nobody cancelled us), raises :class:`RobotError` saying so; a real
        cancellation goes on as itself.  The call is entered first and its timer
        armed only once it waits (:class:`_Bound`), so that an emergency stop
        reaches the robot with as little as possible before it."""
        steps = call.__await__()
        finished, value = _enter(steps, what)
        if finished:
            return cast(T, value)  # it did not wait: no timer was ever made
        return cast(T, await self._rest(steps, value, limit, what))

    async def _rest(
        self, steps: Generator[Any, Any, Any], waiting_on: Any, limit: float, what: str
    ) -> Any:
        """The rest of a call that :func:`_enter` found waiting on ``waiting_on``,
        under a deadline of ``limit`` seconds from now."""
        task = asyncio.current_task()
        assert task is not None
        bound = _Bound(steps, waiting_on, task, limit)
        try:
            result = await bound
        except asyncio.CancelledError:
            if bound.fired:
                if task.uncancel() == 0:
                    raise RobotError(f"robot.{what}() did not answer within {limit:g} s") from None
                raise  # cancelled by someone else as well
            if task.cancelling() == 0:
                raise RobotError(f"robot.{what}() raised CancelledError of its own") from None
            raise
        else:
            if bound.fired:
                task.uncancel()  # the call swallowed our cancellation: forget it
            return result
        finally:
            bound.disarm()

    def _task_group(self) -> asyncio.TaskGroup:
        if self._tasks is None or not self._core.accepting:
            raise ServerStopped("the server is not running")
        return self._tasks

    # ------------------------------------------------------------------ outputs

    def _flush(self) -> None:
        """Carry out what the core produced: verdicts to their submitters, records
        to the subscribers, verdicts to the log."""
        core = self._core
        if core.next_deadline != self._timer_at:
            self._arm_timer()
        if not core.outbox:
            return
        log = logger.isEnabledFor(logging.INFO)
        subscriptions = self._subscriptions
        last: Pending | None = None  # the executed command of the answers, and its record
        submission: Submission | None = None
        fields = _VERDICT_FIELDS
        for out in core.drain():
            if type(out) is Answer:
                # The verdict, built from a literal that names every field (see
                # trusted): the one pydantic record each command costs.
                pending, executed = out.pending, out.executed
                if executed is not last:
                    last = executed
                    submission = None if executed is None else _submission(executed)
                client = pending.client
                verdict = _new(Verdict)
                _set_dict(
                    verdict,
                    {
                        "kind": "verdict",
                        "id": pending.id,
                        "client": client.name,
                        "client_id": client.id,
                        "priority": pending.priority,
                        "command": pending.command,
                        "outcome": out.outcome,
                        "executed": submission,
                        "decision": out.decision,
                        "submitted_at": pending.submitted_at,
                        "decided_at": out.time,
                        "reason": out.reason,
                        "clamped": pending.clamped,
                    },
                )
                _set_fields_set(verdict, fields.copy())
                _set_extra(verdict, None)
                _set_private(verdict, None)
                future: asyncio.Future[Verdict] | None = pending.token
                pending.token = None
                if future is not None and not future.done():
                    future.set_result(verdict)
                if log:
                    logger.info(verdict.log_line())
                if subscriptions:
                    self._publish(verdict)
            elif type(out) is DecisionData:
                if subscriptions:
                    self._publish(self._decision_record(out))
            else:
                assert isinstance(out, NoticeData)
                if subscriptions:
                    self._publish(
                        Notice(time=out.time, event=out.event, client=out.client, detail=out.detail)
                    )

    def _arm_timer(self) -> None:
        """One timer, at the core's next deadline (none when it is infinite)."""
        if not self._core.accepting:
            return
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        at = self._timer_at = self._core.next_deadline
        if at != math.inf:
            self._timer = self._loop.call_at(at, self._on_deadline, at)

    def _on_deadline(self, at: float) -> None:
        """The core's deadline has come: the event happens at its own time (the
        loop may run the timer a clock tick early)."""
        self._timer = None
        self._core.tick(max(at, self._loop.time()))
        self._arm_timer()
        self._flush()

    def _decision_record(self, data: DecisionData) -> Decision:
        if data.record is None:
            data.record = Decision(
                id=data.id,
                time=data.time,
                winner=_submission(data.winner) if data.winner is not None else None,
                outcome=data.outcome,
                losers=tuple(map(_submission, data.losers)),
                expired=tuple(map(_submission, data.expired)),
                refused=tuple(map(_submission, data.refused)),
                omitted=data.omitted,
            )
        return cast(Decision, data.record)

    def _publish(self, record: ServerRecord) -> None:
        for subscription in self._subscriptions:
            subscription.push(record)

    # ------------------------------------------------------------------ clients

    def connect(
        self,
        name: str,
        priority: int = 5,
        *,
        hold: float | None = None,
        max_speed: float | None = None,
        max_turn_rate: float | None = None,
        clamp: bool = False,
    ) -> Client:
        """Connect a client under a unique ``name`` with a default ``priority`` (1..10).

        ``hold``: seconds it keeps control after each accepted command, rejecting
        every command of lower priority meanwhile (twist_mux's timeout; default the
        server's ``default_hold``, 0: the paper's rule; ``math.inf``: until
        :meth:`Client.release`).  ``max_speed`` (m/s: ``speed``, ``|linear|``) and
        ``max_turn_rate`` (rad/s: ``|angular|``) limit its commands: one over a
        limit is refused at ``submit`` (:class:`ClientLimitExceeded`), or brought
        down to the limit if ``clamp`` (its verdict says ``clamped``)."""
        settings = ClientSettings(
            hold=self.config.default_hold if hold is None else hold,
            max_speed=max_speed,
            max_turn_rate=max_turn_rate,
            clamp=clamp,
        )
        entry = self._core.connect(name, priority, self._time(), settings)
        client = self._clients[entry.name] = Client(self, entry)
        logger.info("%s: client %d", entry.name, entry.id)
        self._flush()
        return client

    def run_client(
        self,
        name: str,
        behaviour: ClientBehaviour,
        priority: int = 5,
        *,
        hold: float | None = None,
        max_speed: float | None = None,
        max_turn_rate: float | None = None,
        clamp: bool = False,
    ) -> Client:
        """Connect a client (see :meth:`connect`) and run ``behaviour(client)`` as a
        task the server owns.

        If the behaviour raises, the error is logged, the client is disconnected and
        its pending commands refused; the server and the other clients go on.  When
        the behaviour returns, the client is disconnected.
        """
        tasks = self._task_group()
        client = self.connect(
            name,
            priority,
            hold=hold,
            max_speed=max_speed,
            max_turn_rate=max_turn_rate,
            clamp=clamp,
        )
        task = tasks.create_task(self._run_behaviour(client, behaviour), name=f"client-{name}")
        self._client_tasks[task] = None
        task.add_done_callback(self._forget_client_task)
        return client

    def _forget_client_task(self, task: asyncio.Task[None]) -> None:
        self._client_tasks.pop(task, None)

    async def _run_behaviour(self, client: Client, behaviour: ClientBehaviour) -> None:
        try:
            await behaviour(client)
        except (ServerStopped, ClientDisconnected):
            pass
        except Exception as error:
            logger.exception("client %d (%s) crashed; disconnecting it", client.id, client.name)
            self._core.crashed(client._entry, repr(error), self._loop.time())
            self._flush()
        finally:
            if client.connected:
                self.disconnect_client(client)

    def client(self, name: str) -> Client:
        try:
            return self._clients[name]
        except KeyError:
            raise UnknownClient(name) from None

    @property
    def clients(self) -> tuple[Client, ...]:
        return tuple(self._clients.values())

    def set_priority(self, name: str, priority: int) -> None:
        """Change a client's default priority at run time (its next commands use it)."""
        self._core.set_priority(name, priority, self._time())
        self._flush()

    def release_control(self, client: Client) -> None:
        """End ``client``'s control hold now (what :meth:`Client.release` calls)."""
        self._core.release(client._entry, self._time())
        self._flush()

    def disconnect_client(self, client: Client) -> None:
        """Disconnect ``client`` (what :meth:`Client.disconnect` calls)."""
        if not client.connected:
            return
        self._clients.pop(client.name, None)
        self._core.disconnect(client._entry, self._time())
        self._flush()

    # ------------------------------------------------------------------ submission

    def submit_for(
        self,
        client: Client,
        command: Command,
        priority: int | None,
        *,
        watch: bool,
        release: bool = False,
    ) -> tuple[Pending, asyncio.Future[Verdict]]:
        """Submit ``command`` for ``client`` (what :meth:`Client.submit` calls).

        ``watch``: a cancelled future withdraws the command (for futures handed to
        the caller; :meth:`Client.submit` withdraws by itself when it is cancelled,
        which spares a callback per command).  ``release``: its answer ends the
        client's control hold."""
        if not isinstance(command, Command):
            raise TypeError(f"command: expected a Command, got {command!r}")
        core, entry, clamped = self._core, client._entry, False
        if entry.limited:  # the client's own limits (raises ClientLimitExceeded)
            command, clamped = core.limit(entry, command)
        self.robot.limits.check(command)  # raises CommandOutOfLimits, naming the field
        if clamped or release:
            pending = core.submit(
                entry, command, priority, self._time(), clamped=clamped, release=release
            )
        else:
            pending = core.submit(entry, command, priority, self._time())
        # (the core refuses submissions before the server starts: there is a loop)
        future: asyncio.Future[Verdict] = self._loop.create_future()
        pending.token = future
        if not pending.answered:
            if watch:
                future.add_done_callback(functools.partial(self._cancelled, pending))
            if self._waiter is not None:
                self._wake()
        if core.outbox or core.next_deadline != self._timer_at:
            self._flush()
        return pending, future

    def _cancelled(self, pending: Pending, future: asyncio.Future[Verdict]) -> None:
        if future.cancelled():
            self.withdraw(pending)

    def withdraw(self, pending: Pending) -> None:
        """Its submitter gave up waiting: withdraw ``pending`` if its decision has not
        begun (what a cancelled :meth:`Client.submit` calls)."""
        if not pending.answered:
            self._core.withdraw(pending, self._time())
            self._flush()

    # ------------------------------------------------------------------ the arbiter

    async def _arbitrate(self) -> None:
        """Decide, one decision at a time, while the server runs.  It waits for the
        first submission (which wakes it, through :meth:`_wake`, in the next turn
        of the loop), settles only if the configuration or an open hold asks for
        it, and decides on everything pending."""
        core, config = self._core, self.config
        while not core.stopping:
            if not core.pending:
                self._waiter = waiter = self._loop.create_future()
                await waiter
                continue
            if self._holds or config.settle_turns or config.decision_window > 0:
                try:
                    await self._settle()
                except Exception:  # never expected; deciding late is better than never
                    logger.exception("settling failed; deciding now")
                if not core.pending or core.stopping:
                    continue
            await self._decide_once(core.take())

    def _wake(self) -> None:
        """Wake the arbiter if it waits for a submission."""
        waiter = self._waiter
        if waiter is not None:
            self._waiter = None
            if not waiter.done():
                waiter.set_result(None)

    async def _settle(self) -> None:
        """Let the submissions that belong together arrive (see the module doc).

        The quiet-turn wait is bounded by ``settle_max_turns`` turns in all, so a
        steady stream of submissions cannot put a decision off for ever; open holds
        are still waited for (each wait at most ``hold_timeout``, at most twice)."""
        config, core = self.config, self._core
        if config.decision_window > 0:
            await asyncio.sleep(config.decision_window)
        turns = 0
        for _ in range(3):
            quiet = 0
            while quiet < config.settle_turns and turns < config.settle_max_turns:
                seen = core.arrivals
                await asyncio.sleep(0)
                turns += 1
                quiet = quiet + 1 if core.arrivals == seen else 0
            if self._holds == 0 or core.stopping:
                return
            try:
                async with asyncio.timeout(config.hold_timeout):
                    await self._holds_released.wait()
            except TimeoutError:
                logger.warning("holds still open after %.3f s; deciding", config.hold_timeout)
                return

    async def _decide_once(self, batch: list[Pending]) -> None:
        """One decision over ``batch``.  Whatever goes wrong, every command in it is
        answered before the error goes on: a cancellation propagates (the server
        is stopping); any other error is logged and the arbiter carries on.

        The winner's ``execute`` is entered in this step; only if it waits does the
        rest of it run under its deadline (:meth:`_rest`), so a robot that takes a
        command at once costs no timer and no extra turn of the loop."""
        core = self._core
        try:
            winner = core.decide(batch, self._time())
            if core.outbox:
                self._flush()
            if winner is not None:
                epoch = core.emergency_epoch
                try:
                    steps = self.robot.execute(winner.command).__await__()
                    finished, waiting_on = _enter(steps, "execute")
                    if not finished:
                        await self._rest(steps, waiting_on, self.config.execute_timeout, "execute")
                except Exception as error:
                    outcome, reason = await self._failed(winner, error)
                else:
                    outcome, reason = Outcome.ACCEPTED, ""
                    if self._failures or core.emergency_epoch != epoch:
                        reason = await self._after_execute(winner, epoch)
                control = core.control
                core.executed(outcome, reason, self._time())
                if core.control is not control:
                    logger.info("Control: client %d (%s)", winner.client.id, winner.client.name)
                if outcome is Outcome.ACCEPTED:
                    self._accepted_event.set()
                self._flush()
        except BaseException as error:
            why = (
                "the server stopped while it was executing"
                if isinstance(error, asyncio.CancelledError)
                else f"the server failed: {error!r}"
            )
            core.abandon(why, self._loop.time())
            self._flush()
            if not isinstance(error, Exception):
                raise
            logger.exception("a decision failed; its commands were answered, the server goes on")
            await self._robot_stop("a decision failed")  # whatever it left running

    async def _failed(self, winner: Pending, error: Exception) -> tuple[Outcome, str]:
        """The robot did not take ``winner`` (it raised, or did not answer in time):
        logged once per run of failures, and the robot is stopped."""
        self._failures += 1
        if self._failures == 1:  # once per run of failures, not on every command
            logger.error("robot failed to execute %s: %r", winner.command, error)
        stopped = await self._robot_stop("a command failed")
        return Outcome.FAILED, repr(error) + ("" if stopped else "; stopping failed too")

    async def _after_execute(self, winner: Pending, epoch: int) -> str:
        """The robot took ``winner`` after failures, or while an emergency exit fired
        (``epoch`` is the exit count from before it): the reason its verdict gives."""
        if self._failures:
            logger.warning("robot executes again, after %d failed commands", self._failures)
            self._failures = 0
        reason = ""
        if self._core.emergency_epoch != epoch and winner.command.is_motion:
            # An exit fired while this command was on its way: it must not restart motion.
            stopped = await self._robot_stop("emergency exit during an execute")
            reason = "executed, then stopped by an emergency exit"
            if not stopped:
                reason += " (the stop failed)"
        return reason

    # ------------------------------------------------------------------ locks, exits

    def lock(self, priority: int, owner: str = "", *, timeout: float | None = None) -> Lock:
        """Engage a lock: every command of lower priority is refused until released.

        With a ``timeout`` (s) it is a heartbeat lock (twist_mux's lock timeout, a
        dead-man button): engaged now and whenever :meth:`Lock.renew` was not called
        within ``timeout``.  Pending commands it refuses are answered at once.
        """
        entry = self._core.lock(priority, owner, self._time(), timeout)
        self._flush()
        return Lock(self, entry)

    def renew_lock(self, lock: Lock) -> None:
        """Renew a heartbeat lock (what :meth:`Lock.renew` calls)."""
        self._core.renew(lock._entry, self._time())
        self._flush()

    def release_lock(self, lock: Lock) -> None:
        """Release ``lock`` (what :meth:`Lock.release` calls)."""
        self._core.unlock(lock._entry, self._time())
        self._flush()

    def emergency_exit(self, name: str) -> EmergencyExit:
        """The emergency exit called ``name`` (made on first use)."""
        name = valid_name(name)
        if name not in self._exits:
            self._exits[name] = EmergencyExit(self, self._core.exit(name))
        return self._exits[name]

    async def trigger_exit(self, exit: EmergencyExit, reason: str) -> None:
        """Trigger ``exit`` (what :meth:`EmergencyExit.trigger` calls): the robot's
        stop first, everything else after it."""
        core = self._core
        core.raise_emergency(exit._entry)
        stopped = await self._robot_stop("emergency exit")
        logger.warning("Emergency exit %s: %s", exit.name, reason or "triggered")
        core.emergency_raised(exit._entry, reason, stopped, self._loop.time())
        self._flush()
        if not stopped:
            raise RobotError(f"emergency exit {exit.name!r}: the robot did not take the stop")

    def release_exit(self, exit: EmergencyExit) -> None:
        """Release ``exit`` (what :meth:`EmergencyExit.release` calls)."""
        if exit.triggered:
            self._core.release_emergency(exit._entry, self._time())
            logger.info("Emergency exit %s released", exit.name)
            self._flush()

    @property
    def lock_priority(self) -> int | None:
        """The priority of the highest lock engaged, ``None`` when unlocked."""
        return self._core.lock_priority

    @property
    def emergency(self) -> bool:
        """True while any emergency exit is triggered."""
        return self._core.emergency

    def hold(self) -> Hold:
        """Ask the arbiter to wait before its next decision until this is released
        (at most ``hold_timeout``).  Used by the sensing task, see the module doc."""
        self._holds += 1
        self._holds_released.clear()
        return Hold(self)

    def release_hold(self) -> None:
        """One hold is released (what :meth:`Hold.release` calls)."""
        self._holds -= 1
        if self._holds == 0:
            self._holds_released.set()

    async def _robot_stop(self, why: str) -> bool:
        """Stop the robot; True if it took the stop within ``stop_timeout``.  A stop
        that raises or hangs is logged (as an error, with ``why``), never raised."""
        try:
            await self._bounded(self.robot.stop(), self.config.stop_timeout, "stop")
        except Exception:
            logger.exception("robot.stop() failed (%s)", why)
            return False
        return True

    # ------------------------------------------------------------------ watchdog

    async def _watch(self) -> None:
        """Idle and deadman, on their own timer: sleeps until the next deadline after
        the last accepted command, whatever the arbiter is doing (a hung
        ``execute`` does not hold the deadman back)."""
        config, core = self.config, self._core
        deadman_done = -1  # the accept count the deadman last stopped the robot for
        retry_at = -math.inf  # after a failed deadman stop: when to try again
        while True:
            if core.last_accept is None:
                self._accepted_event.clear()
                await self._accepted_event.wait()
                continue
            count, last = core.accept_count, core.last_accept
            deadlines = []
            if core.control is not None:
                deadlines.append(last + config.idle_after)
            if config.deadman is not None and deadman_done != count:
                deadlines.append(max(last + config.deadman, retry_at))
            if not deadlines:
                self._accepted_event.clear()
                await self._accepted_event.wait()
                continue
            await asyncio.sleep(max(0.0, min(deadlines) - self._loop.time()))
            if core.accept_count != count:
                retry_at = -math.inf
                continue  # something was accepted meanwhile: new deadlines
            now = self._loop.time()
            if core.control is not None and now >= last + config.idle_after:
                logger.info("Idle: no command accepted for %.2f s", now - last)
                core.go_idle(now)
                self._flush()
            deadman = config.deadman
            due = deadman is not None and now >= max(last + deadman, retry_at)
            if deadman is not None and due and deadman_done != count:
                if await self._deadman(now - last):
                    deadman_done = count
                else:
                    retry_at = self._loop.time() + min(deadman, 1.0)

    async def _deadman(self, quiet: float) -> bool:
        """Stop the robot if it is moving (or cannot say); True once it is stopped
        or was not moving, False if the stop failed (the watchdog tries again)."""
        try:
            state = await self.read_state()
            moving = state.motion is not Motion.STOPPED
        except Exception:
            moving = True  # cannot tell: stopping is the safe side
        if not moving:
            return True
        logger.warning("Deadman: robot moving, nothing accepted for %.2f s; stopping", quiet)
        self._core.deadman(quiet, self._loop.time())
        self._flush()
        return await self._robot_stop("deadman")

    # ------------------------------------------------------------------ reading

    async def read_state(self) -> RobotState:
        """Read the robot's state now (and keep it as :attr:`state`); a robot that
        does not answer within ``read_timeout`` raises :class:`RobotError`."""
        self._state = await self._bounded(
            self.robot.read_state(), self.config.read_timeout, "read_state"
        )
        return self._state

    def note_state(self, state: RobotState) -> None:
        """Keep a state someone else read (the sensing task) as :attr:`state`."""
        self._state = state

    @property
    def state(self) -> RobotState | None:
        """The robot's last known state (odometry, velocities, motion)."""
        return self._state

    @property
    def history(self) -> tuple[Decision, ...]:
        """The last ``history_size`` decisions, oldest first."""
        return tuple(map(self._decision_record, self._core.history))

    @property
    def control(self) -> Control | None:
        """Who has control and since when; ``None`` when idle (the core's, as a
        record, built again only when control changes)."""
        entry, since = self._core.control, self._core.control_since
        if entry is None:
            return None
        record = self._control
        if record is None or record.client_id != entry.id or record.since != since:
            record = self._control = Control(client=entry.name, client_id=entry.id, since=since)
        return record

    @property
    def active_client(self) -> str | None:
        """The name of the client in control, ``None`` when idle."""
        control = self._core.control
        return control.name if control is not None else None

    @property
    def running(self) -> bool:
        return self._core.accepting

    @property
    def decision_count(self) -> int:
        """How many decisions the server has made."""
        return self._core.decision_count

    @property
    def pending_count(self) -> int:
        return len(self._core.pending)

    @property
    def verdict_counts(self) -> dict[Outcome, int]:
        """How many verdicts of each outcome the server has given."""
        return self._core.verdict_counts

    def subscribe(self) -> Subscription:
        """Subscribe to every verdict, decision and notice from now on."""
        subscription = Subscription(self, self.config.subscriber_queue)
        if self._core.stopping:
            subscription.close()
        else:
            self._subscriptions[subscription] = None
        return subscription

    def unsubscribe(self, subscription: Subscription) -> None:
        """Stop sending to ``subscription`` (what :meth:`Subscription.close` calls)."""
        self._subscriptions.pop(subscription, None)

    @contextlib.asynccontextmanager
    async def records(self) -> AsyncIterator[Subscription]:
        """``async with server.records() as stream: async for record in stream: ...``"""
        subscription = self.subscribe()
        try:
            yield subscription
        finally:
            subscription.close()
