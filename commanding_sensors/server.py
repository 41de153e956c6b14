"""The server (the paper's multiplexer): one arbiter task between many clients and
one low-level controller.

::

    async with Server(robot) as server:
        nav = server.connect("navigator", priority=9)
        verdict = await nav.submit(Command.go_forward(speed=0.3))

How commands that arrive together are decided together
-------------------------------------------------------
A submission appends to the pending list and wakes the arbiter.  Before deciding,
the arbiter lets the event loop run on until submissions stop arriving:

1. if ``decision_window`` > 0 it first waits that many seconds;
2. it then yields to the event loop (``asyncio.sleep(0)``) until ``settle_turns``
   consecutive turns pass with no new submission (at most ``settle_max_turns``
   turns in all, so a steady stream cannot put a decision off for ever).  Clients
   woken by the same event (the same sensor reading, the same turn of the loop) run
   in the same turn, so their commands are all pending by then;
3. while any *hold* is open (:meth:`Server.hold`) it waits for the holds to be
   released (at most ``hold_timeout``), then settles again.  The sensing task holds
   the server from publishing a reading until every subscriber has reacted to it,
   which ties decisions to the sensing cycle even for clients that take several
   turns of the loop to react.

Only then does it call :func:`~commanding_sensors.decision.decide` on everything
pending.  Commands that arrive while the winner is executing wait for the next
decision.

Every submitted command gets exactly one :class:`~commanding_sensors.commands.Verdict`:
from a decision, from a lock or emergency exit engaging while it was pending, from
its client disconnecting, or from the server stopping.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import random
from collections import deque
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field

from .commands import Command, Outcome, Priority, Submission, Verdict
from .decision import decide, refuses
from .robot import Motion, Robot, RobotError, RobotState

T = TypeVar("T")

logger = logging.getLogger("commanding_sensors.server")

__all__ = [
    "Client",
    "ClientDisconnected",
    "Control",
    "Decision",
    "EmergencyExit",
    "Hold",
    "Lock",
    "Notice",
    "Server",
    "ServerConfig",
    "ServerRecord",
    "ServerStopped",
    "Subscription",
    "UnknownClient",
]


class ServerStopped(RuntimeError):
    """The server is not running (not started yet, or stopped): nothing can be submitted."""


class ClientDisconnected(RuntimeError):
    """This client was disconnected from the server."""


class UnknownClient(KeyError):
    """No client of that name is connected."""

    def __str__(self) -> str:
        return f"no client named {self.args[0]!r} is connected"


class ServerConfig(BaseModel):
    """The server's settings; every field has a sane default."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, strict=True)

    history_size: int = Field(1000, ge=1, description="decisions kept in server.history")
    settle_turns: int = Field(1, ge=0, description="quiet event-loop turns before deciding")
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
    subscriber_queue: int = Field(10_000, ge=1, description="records buffered per subscriber")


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
    """Who has control: the client whose command was accepted last, and since when."""

    model_config = ConfigDict(frozen=True)

    client: str
    client_id: int
    since: float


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
]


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


class _PriorityArg(BaseModel):
    priority: Priority


class _NameArg(BaseModel):
    name: str = Field(min_length=1)


def _valid_priority(priority: int) -> int:
    return _PriorityArg(priority=priority).priority


class _Pending:
    """A submitted command waiting for its verdict (internal, hot path: no pydantic)."""

    __slots__ = ("answered", "client", "command", "future", "id", "priority", "submitted_at")

    def __init__(
        self,
        id: int,
        client: Client,
        priority: int,
        command: Command,
        submitted_at: float,
        future: asyncio.Future[Verdict],
    ) -> None:
        self.id = id
        self.client = client
        self.priority = priority
        self.command = command
        self.submitted_at = submitted_at
        self.future = future
        self.answered = False

    def withdraw_if_cancelled(self, future: asyncio.Future[Verdict]) -> None:
        if future.cancelled() and not self.answered:
            self.client.server._withdraw(self)

    def submission(self) -> Submission:
        return Submission(
            id=self.id,
            client=self.client.name,
            client_id=self.client.id,
            priority=self.priority,
            command=self.command,
        )


class Client:
    """A connection to the server, made by :meth:`Server.connect`.

    ``priority`` is the default priority of its commands (changeable at run time by
    :meth:`Server.set_priority`); ``id`` is its number, as the paper's logs print it.
    """

    def __init__(self, server: Server, name: str, id: int, priority: int) -> None:
        self.server = server
        self.name = name
        self.id = id
        self.priority = priority
        self.connected = True
        self.accepted = 0
        self.rejected = 0

    def __repr__(self) -> str:
        return f"Client({self.name!r}, id={self.id}, priority={self.priority})"

    def submit_nowait(
        self, command: Command, *, priority: int | None = None
    ) -> asyncio.Future[Verdict]:
        """Submit ``command`` and return at once a future of its verdict."""
        return self.server._submit(self, command, priority)

    async def submit(self, command: Command, *, priority: int | None = None) -> Verdict:
        """Submit ``command`` (at this client's priority unless ``priority`` is given)
        and wait for its verdict."""
        return await self.server._submit(self, command, priority)

    def disconnect(self) -> None:
        """Leave the server; pending commands of this client are refused."""
        self.server._disconnect(self)

    @property
    def state(self) -> RobotState | None:
        """The robot's last known state (the server's, read-only)."""
        return self.server.state

    @property
    def history(self) -> tuple[Decision, ...]:
        return self.server.history


class Lock:
    """While engaged, refuses every command of lower priority than ``priority``."""

    def __init__(self, server: Server, priority: int, owner: str) -> None:
        self.server = server
        self.priority = priority
        self.owner = owner
        self.engaged = True

    def release(self) -> None:
        self.server._release_lock(self)

    def __enter__(self) -> Lock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


class Hold:
    """Asks the arbiter to wait before deciding (see the module's docstring)."""

    def __init__(self, server: Server) -> None:
        self._server = server
        self._open = True

    def release(self) -> None:
        if self._open:
            self._open = False
            self._server._release_hold()

    def __enter__(self) -> Hold:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


class EmergencyExit:
    """An emergency exit: it bypasses the server and stops the robot directly.

    :meth:`trigger` calls the robot's ``stop`` at once, whatever the arbiter is
    doing.  The only thing it does first is raise the emergency flag (a counter: no
    motion command is executed while any exit is triggered, so none can slip in
    while the stop is on its way).  Only after the stop does it refuse the pending
    motion commands, log and announce, so its latency does not depend on how many
    commands are pending, who subscribes or the log level.  :meth:`release` lets
    motion resume.
    """

    def __init__(self, server: Server, name: str) -> None:
        self.server = server
        self.name = name
        self.triggered = False
        self.reason = ""
        self.count = 0

    async def trigger(self, reason: str = "") -> None:
        """Stop the robot now.

        A stop that raises or does not answer within ``stop_timeout`` is logged and
        announced (a ``stop-failed`` notice), and then raises :class:`RobotError`;
        the exit stays triggered either way, and pending motion is refused."""
        server = self.server
        server._raise_emergency(self)
        stopped = await server._robot_stop(f"emergency exit {self.name!r}")
        server._emergency_raised(self, reason, stopped)
        if not stopped:
            raise RobotError(f"emergency exit {self.name!r}: the robot did not take the stop")

    def release(self) -> None:
        self.server._release_emergency(self)


class Subscription:
    """An async iterator over the server's records (:data:`ServerRecord`).

    It never slows the server: when it falls more than ``subscriber_queue`` records
    behind, the oldest are dropped and counted in ``dropped``.  It ends when the
    server stops or when :meth:`close` is called.
    """

    def __init__(self, server: Server, size: int) -> None:
        self._server = server
        self._queue: deque[ServerRecord | None] = deque()
        self._size = size
        self._ready = asyncio.Event()
        self.dropped = 0
        self.closed = False

    def _push(self, record: ServerRecord | None) -> None:
        if len(self._queue) >= self._size:
            self._queue.popleft()
            self.dropped += 1
        self._queue.append(record)
        self._ready.set()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._server._subscriptions.pop(self, None)
            self._push(None)

    def __aiter__(self) -> Subscription:
        return self

    async def __anext__(self) -> ServerRecord:
        while not self._queue:
            self._ready.clear()
            await self._ready.wait()
        record = self._queue.popleft()
        if record is None:
            self.closed = True
            raise StopAsyncIteration
        return record


ClientBehaviour = Callable[[Client], Awaitable[None]]


class _Bound:
    """The deadline of one call into the robot (see :meth:`Server._bounded`)."""

    __slots__ = ("fired", "limit", "task", "timer")

    def __init__(self, task: asyncio.Task[Any], limit: float) -> None:
        self.task = task
        self.limit = limit
        self.timer: asyncio.TimerHandle | None = None
        self.fired = False

    def arm(self) -> None:
        """The call is waiting: start its clock."""
        self.timer = asyncio.get_running_loop().call_later(self.limit, self._fire)

    def disarm(self) -> None:
        if self.timer is not None:
            self.timer.cancel()

    def _fire(self) -> None:
        self.fired = True
        self.task.cancel()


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
        self._rng = random.Random(self.config.seed)
        self._clients: dict[str, Client] = {}
        self._next_client_id = 1
        self._next_command_id = 1
        self._next_decision_id = 1
        self._pending: dict[int, _Pending] = {}  # by id, in submission order
        self._arrivals = 0
        self._wakeup = asyncio.Event()
        self._accepted_event = asyncio.Event()
        self._holds = 0
        self._holds_released = asyncio.Event()
        self._locks: list[Lock] = []
        self._lock_cache: int | None = None  # the highest lock's priority
        self._triggered = 0  # how many emergency exits are triggered
        self._exits: dict[str, EmergencyExit] = {}
        self._emergency_epoch = 0
        self._history: deque[Decision] = deque(maxlen=self.config.history_size)
        # A dict, not a set: records go to subscribers in the order they subscribed.
        self._subscriptions: dict[Subscription, None] = {}
        self._state: RobotState | None = None
        self._control: Control | None = None
        self._last_accept: float | None = None
        self._accept_count = 0
        self._running = False
        self._stopping = False
        self._executing: _Pending | None = None
        self._failures = 0  # commands the robot failed since it last executed one
        self._winner: _Pending | None = None  # the winner of the decision in progress
        self._tasks: asyncio.TaskGroup | None = None
        self._arbiter: asyncio.Task[None] | None = None
        self._watchdog: asyncio.Task[None] | None = None
        self._client_tasks: dict[asyncio.Task[None], None] = {}
        self.verdict_counts: dict[Outcome, int] = dict.fromkeys(Outcome, 0)

    # ------------------------------------------------------------------ lifecycle

    async def __aenter__(self) -> Server:
        if self._running or self._stopping:
            raise RuntimeError("a Server can be entered once")
        self._loop = asyncio.get_running_loop()
        # The first state is read before anything starts, so that a cancelled (or
        # timed-out) entry leaves nothing running behind it.
        with contextlib.suppress(Exception):
            self._state = await self._bounded(
                self.robot.read_state(), self.config.read_timeout, "read_state"
            )
        self._tasks = asyncio.TaskGroup()
        await self._tasks.__aenter__()
        self._running = True
        self._arbiter = self._tasks.create_task(self._arbitrate(), name="server-arbiter")
        self._arbiter.add_done_callback(self._arbiter_ended)
        self._watchdog = self._tasks.create_task(self._watch(), name="server-watchdog")
        logger.info("Server starts as process 0")
        self._notice("start")
        return self

    async def __aexit__(self, exc_type: object, exc: object, tb: object) -> None:
        assert self._tasks is not None
        self._stopping = True
        self._running = False
        for pending in self._take_pending():
            self._answer_alone(pending, Outcome.REFUSED, "the server is stopping")
        self._wakeup.set()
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
                try:
                    # Whatever happened, the robot is stopped.  A second cancellation
                    # does not cut the stop short, and the stop itself is bounded by
                    # stop_timeout, so leaving takes bounded time even if it hangs.
                    stop = asyncio.ensure_future(self._robot_stop("server stopping"))
                    cancelled |= await _uncancellable(stop)
                    if not stop.result():
                        self._notice("stop-failed", None, "the final stop failed")
                        if exc is None and not cancelled:
                            raise RobotError(
                                "the server stopped but the robot did not take the stop "
                                "(see the log)"
                            )
                finally:
                    self._notice("stop")
                    for subscription in list(self._subscriptions):
                        subscription.close()
        if cancelled:
            raise asyncio.CancelledError

    def _arbiter_ended(self, task: asyncio.Task[None]) -> None:
        """The arbiter survives every robot fault; should it end anyway (someone
        cancelled it), the server stops taking commands instead of leaving them
        unanswered, and the robot is stopped."""
        if self._stopping:
            return
        self._running = False
        logger.critical("the arbiter ended while the server was running; it takes no more")
        for pending in self._take_pending():
            self._answer_alone(pending, Outcome.REFUSED, "the server's arbiter ended")
        self._notice("crash", None, "the arbiter ended")
        if self._tasks is not None:
            with contextlib.suppress(RuntimeError):  # the task group is already ending
                self._tasks.create_task(self._robot_stop("the arbiter ended"))

    async def _bounded(self, call: Awaitable[T], limit: float, what: str) -> T:
        """Await a call into the robot for at most ``limit`` seconds.

        A call that does not answer in time, or that raises ``CancelledError`` of
        its own (nobody cancelled us), raises :class:`RobotError` saying so; a real
        cancellation goes on as itself.  The call is entered first and its timer
        armed only once it waits (on the next turn of the loop), so that an
        emergency stop reaches the robot with as little as possible before it."""
        task = asyncio.current_task()
        assert task is not None
        bound = _Bound(task, limit)
        arming = self._loop.call_soon(bound.arm)
        try:
            result = await call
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
            arming.cancel()
            bound.disarm()

    def _task_group(self) -> asyncio.TaskGroup:
        if self._tasks is None or not self._running:
            raise ServerStopped("the server is not running")
        return self._tasks

    # ------------------------------------------------------------------ clients

    def connect(self, name: str, priority: int = 5) -> Client:
        """Connect a client under a unique ``name`` with a default ``priority`` (1..10)."""
        name = _NameArg(name=name).name
        priority = _valid_priority(priority)
        if self._stopping:
            raise ServerStopped("the server has stopped")
        if name in self._clients:
            raise ValueError(f"name: a client named {name!r} is already connected")
        client = Client(self, name, self._next_client_id, priority)
        self._next_client_id += 1
        self._clients[name] = client
        logger.info("%s: client %d", name, client.id)
        self._notice("connect", name, f"client {client.id}, priority {priority}")
        return client

    def run_client(self, name: str, behaviour: ClientBehaviour, priority: int = 5) -> Client:
        """Connect a client and run ``behaviour(client)`` as a task the server owns.

        If the behaviour raises, the error is logged, the client is disconnected and
        its pending commands refused; the server and the other clients go on.  When
        the behaviour returns, the client is disconnected.
        """
        tasks = self._task_group()
        client = self.connect(name, priority)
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
            self._notice("crash", client.name, repr(error))
        finally:
            if client.connected:
                self._disconnect(client)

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
        priority = _valid_priority(priority)
        client = self.client(name)
        client.priority = priority
        self._notice("priority", name, str(priority))

    def _disconnect(self, client: Client) -> None:
        if not client.connected:
            return
        client.connected = False
        self._clients.pop(client.name, None)
        for pending in [p for p in self._pending.values() if p.client is client]:
            del self._pending[pending.id]
            self._answer_alone(pending, Outcome.REFUSED, "its client disconnected")
        self._notice("disconnect", client.name)

    # ------------------------------------------------------------------ submission

    def _submit(
        self, client: Client, command: Command, priority: int | None
    ) -> asyncio.Future[Verdict]:
        if not isinstance(command, Command):
            raise TypeError(f"command: expected a Command, got {command!r}")
        self.robot.limits.check(command)  # raises CommandOutOfLimits, naming the field
        if priority is None:
            priority = client.priority
        elif type(priority) is not int or not 1 <= priority <= 10:
            priority = _valid_priority(priority)  # raises, naming the field and value
        if not self._running:
            raise ServerStopped("the server is not running; nothing can be submitted")
        if not client.connected:
            raise ClientDisconnected(f"client {client.name!r} is disconnected")
        future: asyncio.Future[Verdict] = self._loop.create_future()
        pending = _Pending(
            self._next_command_id, client, priority, command, self._loop.time(), future
        )
        self._next_command_id += 1
        if (self._lock_cache is not None or self._triggered) and refuses(
            command, priority, self._lock_cache, self._triggered > 0
        ):
            self._answer_alone(pending, Outcome.REFUSED, self._refusal_reason())
        else:
            self._pending[pending.id] = pending
            self._arrivals += 1
            self._wakeup.set()
            future.add_done_callback(pending.withdraw_if_cancelled)
        return future

    def _withdraw(self, pending: _Pending) -> None:
        """Its submitter gave up waiting: if it is still pending (its decision has
        not begun), it is withdrawn and never executed."""
        if self._pending.pop(pending.id, None) is not None:
            self._answer_alone(pending, Outcome.WITHDRAWN, "its submitter stopped waiting")

    def _take_pending(self) -> list[_Pending]:
        taken = list(self._pending.values())
        self._pending.clear()
        return taken

    # ------------------------------------------------------------------ the arbiter

    async def _arbitrate(self) -> None:
        while not self._stopping:
            await self._wakeup.wait()
            self._wakeup.clear()
            if not self._pending or self._stopping:
                continue
            try:
                await self._settle()
            except Exception:  # never expected; deciding late is better than never
                logger.exception("settling failed; deciding now")
            if self._pending:
                await self._decide_once(self._take_pending())

    async def _settle(self) -> None:
        """Let the submissions that belong together arrive (see the module doc).

        The quiet-turn wait is bounded by ``settle_max_turns`` turns in all, so a
        steady stream of submissions cannot put a decision off for ever; open holds
        are still waited for (each wait at most ``hold_timeout``, at most twice)."""
        config = self.config
        if config.decision_window > 0:
            await asyncio.sleep(config.decision_window)
        turns = 0
        for _ in range(3):
            quiet = 0
            while quiet < config.settle_turns and turns < config.settle_max_turns:
                seen = self._arrivals
                await asyncio.sleep(0)
                turns += 1
                quiet = quiet + 1 if self._arrivals == seen else 0
            if self._holds == 0 or self._stopping:
                return
            try:
                async with asyncio.timeout(config.hold_timeout):
                    await self._holds_released.wait()
            except TimeoutError:
                logger.warning("holds still open after %.3f s; deciding", config.hold_timeout)
                return

    async def _decide_once(self, batch: list[_Pending]) -> None:
        """One decision over ``batch``.  Whatever goes wrong, every command in it is
        answered before the error goes on: a cancellation propagates (the server
        is stopping); any other error is logged and the arbiter carries on."""
        try:
            await self._decide(batch)
        except BaseException as error:
            why = (
                "the server stopped while it was executing"
                if isinstance(error, asyncio.CancelledError)
                else f"the server failed: {error!r}"
            )

            now = self._loop.time()
            for pending in batch:
                if not pending.answered:
                    running = pending is self._executing or pending is self._winner
                    outcome = Outcome.FAILED if running else Outcome.REFUSED
                    self._answer(pending, outcome, now, None, None, why)
            if not isinstance(error, Exception):
                raise
            logger.exception("a decision failed; its commands were answered, the server goes on")
        finally:
            self._winner = None

    async def _decide(self, batch: list[_Pending]) -> None:
        now = self._loop.time()
        choice = decide(
            batch,
            now=now,
            lock=self._lock_priority(),
            emergency=self._emergency(),
            rng=self._rng,
            default_ttl=self.config.default_ttl,
        )
        decision_id = self._next_decision_id
        self._next_decision_id += 1
        for pending in choice.expired:
            self._answer(pending, Outcome.EXPIRED, now, decision_id, None, "older than its ttl")
        for pending in choice.refused:
            self._answer(pending, Outcome.REFUSED, now, decision_id, None, self._refusal_reason())
        winner = self._winner = choice.winner
        outcome: Outcome | None = None
        executed: Submission | None = None
        if winner is not None:
            executed = winner.submission()
            outcome, reason = await self._execute(winner)
            done = self._loop.time()
            self._answer(winner, outcome, done, decision_id, executed, reason)
            lost = f"lost to {winner.command.name} from {winner.client.id}"
            if outcome is not Outcome.ACCEPTED:
                lost += f", which {outcome}"
            for pending in choice.rejected:
                self._answer(pending, Outcome.REJECTED, done, decision_id, executed, lost)
        keep = self.config.decision_keep
        listed = [choice.rejected[:keep], choice.expired[:keep], choice.refused[:keep]]
        everyone = len(choice.rejected) + len(choice.expired) + len(choice.refused)
        decision = Decision(
            id=decision_id,
            time=now,
            winner=executed,
            outcome=outcome,
            losers=tuple(p.submission() for p in listed[0]),
            expired=tuple(p.submission() for p in listed[1]),
            refused=tuple(p.submission() for p in listed[2]),
            omitted=everyone - sum(map(len, listed)),
        )
        self._history.append(decision)
        self._publish(decision)

    async def _execute(self, winner: _Pending) -> tuple[Outcome, str]:
        epoch = self._emergency_epoch
        self._executing = winner
        try:
            await self._bounded(
                self.robot.execute(winner.command), self.config.execute_timeout, "execute"
            )
        except Exception as error:
            self._failures += 1
            if self._failures == 1:  # once per run of failures, not on every command
                logger.error("robot failed to execute %s: %r", winner.command, error)
            stopped = await self._robot_stop("a command failed")
            return Outcome.FAILED, repr(error) + ("" if stopped else "; stopping failed too")
        finally:
            self._executing = None
        if self._failures:
            logger.warning("robot executes again, after %d failed commands", self._failures)
            self._failures = 0
        reason = ""
        if self._emergency_epoch != epoch and winner.command.is_motion:
            # An exit fired while this command was on its way: it must not restart motion.
            stopped = await self._robot_stop("emergency exit during an execute")
            reason = "executed, then stopped by an emergency exit"
            if not stopped:
                reason += " (the stop failed)"
        now = self._loop.time()
        self._last_accept = now
        self._accept_count += 1
        self._accepted_event.set()
        client = winner.client
        if self._control is None or self._control.client != client.name:
            self._control = Control(client=client.name, client_id=client.id, since=now)
            logger.info("Control: client %d (%s)", client.id, client.name)
            self._notice("control", client.name)
        return Outcome.ACCEPTED, reason

    # ------------------------------------------------------------------ verdicts

    def _answer(
        self,
        pending: _Pending,
        outcome: Outcome,
        now: float,
        decision: int | None,
        executed: Submission | None,
        reason: str,
    ) -> None:
        if pending.answered:
            raise AssertionError(f"command {pending.id} answered twice")
        pending.answered = True
        future = pending.future
        verdict = Verdict(
            kind="verdict",
            id=pending.id,
            client=pending.client.name,
            client_id=pending.client.id,
            priority=pending.priority,
            command=pending.command,
            outcome=outcome,
            executed=executed,
            decision=decision,
            submitted_at=pending.submitted_at,
            decided_at=now,
            reason=reason,
        )
        if not future.done():
            future.set_result(verdict)
        self.verdict_counts[outcome] += 1
        if outcome is Outcome.ACCEPTED:
            pending.client.accepted += 1
        elif outcome is Outcome.REJECTED:
            pending.client.rejected += 1
        if logger.isEnabledFor(logging.INFO):
            logger.info(verdict.log_line())
        self._publish(verdict)

    def _answer_alone(self, pending: _Pending, outcome: Outcome, reason: str) -> None:
        self._answer(pending, outcome, self._loop.time(), None, None, reason)

    # ------------------------------------------------------------------ locks, exits

    def lock(self, priority: int, owner: str = "") -> Lock:
        """Engage a lock: every command of lower priority is refused until released.

        Pending commands it refuses are answered at once.
        """
        lock = Lock(self, _valid_priority(priority), owner)
        self._locks.append(lock)
        self._locks_changed()
        self._notice("lock", owner or None, f"priority {lock.priority}")
        self._refuse_pending()
        return lock

    def _release_lock(self, lock: Lock) -> None:
        if lock.engaged:
            lock.engaged = False
            self._locks.remove(lock)
            self._locks_changed()
            self._notice("unlock", lock.owner or None, f"priority {lock.priority}")

    def _lock_priority(self) -> int | None:
        return self._lock_cache

    def _emergency(self) -> bool:
        return self._triggered > 0

    def _locks_changed(self) -> None:
        self._lock_cache = min((lock.priority for lock in self._locks), default=None)
        self._triggered = sum(exit.triggered for exit in self._exits.values())

    def _refusal_reason(self) -> str:
        if self._emergency():
            names = [e.name for e in self._exits.values() if e.triggered]
            return f"emergency exit engaged: {', '.join(names)}"
        return f"locked at priority {self._lock_priority()}"

    def _refuse_pending(self) -> None:
        lock, emergency = self._lock_priority(), self._emergency()
        refused = [
            p for p in self._pending.values() if refuses(p.command, p.priority, lock, emergency)
        ]
        if not refused:
            return
        reason = self._refusal_reason()
        for pending in refused:
            del self._pending[pending.id]
            self._answer_alone(pending, Outcome.REFUSED, reason)

    def emergency_exit(self, name: str) -> EmergencyExit:
        """The emergency exit called ``name`` (made on first use)."""
        name = _NameArg(name=name).name
        if name not in self._exits:
            self._exits[name] = EmergencyExit(self, name)
        return self._exits[name]

    def _raise_emergency(self, exit: EmergencyExit) -> None:
        """The part of a trigger that comes before the stop: O(1), nothing else."""
        if not exit.triggered:
            exit.triggered = True
            self._triggered += 1
        self._emergency_epoch += 1

    def _emergency_raised(self, exit: EmergencyExit, reason: str, stopped: bool) -> None:
        """The rest of a trigger, once the stop has been called."""
        exit.reason = reason
        exit.count += 1
        logger.warning("Emergency exit %s: %s", exit.name, reason or "triggered")
        self._notice("emergency", exit.name, reason)
        if not stopped:
            self._notice("stop-failed", exit.name, "the emergency stop failed")
        self._refuse_pending()

    def _release_emergency(self, exit: EmergencyExit) -> None:
        if exit.triggered:
            exit.triggered = False
            self._locks_changed()
            logger.info("Emergency exit %s released", exit.name)
            self._notice("release", exit.name)

    @property
    def lock_priority(self) -> int | None:
        """The priority of the highest lock engaged, ``None`` when unlocked."""
        return self._lock_priority()

    @property
    def emergency(self) -> bool:
        """True while any emergency exit is triggered."""
        return self._emergency()

    def hold(self) -> Hold:
        """Ask the arbiter to wait before its next decision until this is released
        (at most ``hold_timeout``).  Used by the sensing task, see the module doc."""
        self._holds += 1
        self._holds_released.clear()
        return Hold(self)

    def _release_hold(self) -> None:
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
        config = self.config
        deadman_done = -1  # the accept count the deadman last stopped the robot for
        retry_at = -math.inf  # after a failed deadman stop: when to try again
        while True:
            if self._last_accept is None:
                self._accepted_event.clear()
                await self._accepted_event.wait()
                continue
            count, last = self._accept_count, self._last_accept
            deadlines = []
            if self._control is not None:
                deadlines.append(last + config.idle_after)
            if config.deadman is not None and deadman_done != count:
                deadlines.append(max(last + config.deadman, retry_at))
            if not deadlines:
                self._accepted_event.clear()
                await self._accepted_event.wait()
                continue
            await asyncio.sleep(max(0.0, min(deadlines) - self._loop.time()))
            if self._accept_count != count:
                retry_at = -math.inf
                continue  # something was accepted meanwhile: new deadlines
            now = self._loop.time()
            if self._control is not None and now >= last + config.idle_after:
                logger.info("Idle: no command accepted for %.2f s", now - last)
                self._control = None
                self._notice("idle", None, f"no command accepted for {now - last:.2f} s")
            deadman = config.deadman
            if (
                deadman is not None
                and deadman_done != count
                and now >= max(last + deadman, retry_at)
            ):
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
        self._notice("deadman", None, f"nothing accepted for {quiet:.2f} s")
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
        return tuple(self._history)

    @property
    def control(self) -> Control | None:
        """Who has control and since when; ``None`` when idle."""
        return self._control

    @property
    def active_client(self) -> str | None:
        """The name of the client in control, ``None`` when idle."""
        return self._control.client if self._control is not None else None

    @property
    def running(self) -> bool:
        return self._running

    @property
    def decision_count(self) -> int:
        """How many decisions the server has made."""
        return self._next_decision_id - 1

    @property
    def pending_count(self) -> int:
        return len(self._pending)

    def subscribe(self) -> Subscription:
        """Subscribe to every verdict, decision and notice from now on."""
        subscription = Subscription(self, self.config.subscriber_queue)
        if self._stopping:
            subscription.close()
        else:
            self._subscriptions[subscription] = None
        return subscription

    def _publish(self, record: ServerRecord) -> None:
        for subscription in self._subscriptions:
            subscription._push(record)

    def _notice(self, event: NoticeEvent, client: str | None = None, detail: str = "") -> None:
        if self._subscriptions:
            now = asyncio.get_running_loop().time()
            self._publish(Notice(time=now, event=event, client=client, detail=detail))

    @contextlib.asynccontextmanager
    async def records(self) -> AsyncIterator[Subscription]:
        """``async with server.records() as stream: async for record in stream: ...``"""
        subscription = self.subscribe()
        try:
            yield subscription
        finally:
            subscription.close()
