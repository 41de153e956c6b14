"""What a client holds of the server: its connection, locks, holds, emergency
exits and subscriptions.

Each handle talks to the server through :class:`ServerPort`, a narrow interface
the server implements (and nothing else of it), over the core's plain state
(:mod:`commanding_sensors.arbitration`), so this module imports neither the
server nor asyncio's tasks.
"""

from __future__ import annotations

import asyncio
import math
from collections import deque
from collections.abc import Awaitable
from typing import TYPE_CHECKING, Generic, Protocol, TypeVar, overload

from .arbitration import ClientEntry, ExitEntry, LockEntry, Pending, valid_priority
from .commands import Command, Verdict
from .robot import RobotState

if TYPE_CHECKING:
    from .server import Decision, ServerRecord

__all__ = ["Client", "EmergencyExit", "Hold", "Lock", "ServerPort", "Subscription"]

T = TypeVar("T")


class _Read(Generic[T]):
    """A read-only attribute of a handle that is its core entry's attribute of the
    same name (the core's state is the one truth; the handle only shows it)."""

    def __init__(self, doc: str = "") -> None:
        self.__doc__ = doc

    def __set_name__(self, owner: type, name: str) -> None:
        self._name = name

    @overload
    def __get__(self, handle: None, owner: type) -> _Read[T]: ...

    @overload
    def __get__(self, handle: object, owner: type) -> T: ...

    def __get__(self, handle: object, owner: type) -> T | _Read[T]:
        if handle is None:
            return self
        value: T = getattr(handle._entry, self._name)  # type: ignore[attr-defined]
        return value


class ServerPort(Protocol):
    """The server as its handles see it, and nothing else of it."""

    def submit_for(
        self,
        client: Client,
        command: Command,
        priority: int | None,
        *,
        watch: bool,
        release: bool = False,
    ) -> tuple[Pending, asyncio.Future[Verdict]]: ...

    def withdraw(self, pending: Pending) -> None: ...

    def disconnect_client(self, client: Client) -> None: ...

    def release_control(self, client: Client) -> None: ...

    def release_lock(self, lock: Lock) -> None: ...

    def renew_lock(self, lock: Lock) -> None: ...

    def release_hold(self) -> None: ...

    def trigger_exit(self, exit: EmergencyExit, reason: str) -> Awaitable[None]: ...

    def release_exit(self, exit: EmergencyExit) -> None: ...

    def unsubscribe(self, subscription: Subscription) -> None: ...

    @property
    def state(self) -> RobotState | None: ...

    @property
    def history(self) -> tuple[Decision, ...]: ...


class Client:
    """A connection to the server, made by ``Server.connect``.

    ``priority`` is the default priority of its commands (changeable at run time by
    ``Server.set_priority``); ``id`` is its number, as the paper's logs print it.
    ``hold``, ``max_speed``, ``max_turn_rate`` and ``clamp`` are the settings it
    was connected with (see ``Server.connect``).
    """

    __slots__ = ("_entry", "server")

    def __init__(self, server: ServerPort, entry: ClientEntry) -> None:
        self.server = server
        self._entry = entry

    name: _Read[str] = _Read()
    id: _Read[int] = _Read()
    connected: _Read[bool] = _Read()
    accepted: _Read[int] = _Read("How many of its commands were accepted.")
    rejected: _Read[int] = _Read("How many of its commands lost their decision.")
    hold: _Read[float] = _Read("Seconds it keeps control after each accepted command.")
    max_speed: _Read[float | None] = _Read("Its limit on speed and |linear| (m/s).")
    max_turn_rate: _Read[float | None] = _Read("Its limit on |angular| (rad/s).")
    clamp: _Read[bool] = _Read("Commands over its limits are clamped, not refused.")

    @property
    def holding(self) -> bool:
        """True while its control hold is active (as of the server's last event)."""
        return self._entry.held_until != -math.inf

    @property
    def priority(self) -> int:
        return self._entry.priority

    @priority.setter
    def priority(self, priority: int) -> None:
        self._entry.priority = valid_priority(priority)

    def __repr__(self) -> str:
        return f"Client({self.name!r}, id={self.id}, priority={self.priority})"

    def submit_nowait(
        self, command: Command, *, priority: int | None = None, release: bool = False
    ) -> asyncio.Future[Verdict]:
        """Submit ``command`` and return at once a future of its verdict.  Cancelling
        the future before its decision withdraws the command."""
        return self.server.submit_for(self, command, priority, watch=True, release=release)[1]

    async def submit(
        self, command: Command, *, priority: int | None = None, release: bool = False
    ) -> Verdict:
        """Submit ``command`` (at this client's priority unless ``priority`` is given)
        and wait for its verdict.  Cancelled before its decision (a timeout, say), the
        command is withdrawn and never executed.

        ``release``: this client lets its control hold go once the command is
        answered (``submit(Command.stop(), release=True)``: stop, then hand over)."""
        pending, future = self.server.submit_for(
            self, command, priority, watch=False, release=release
        )
        try:
            return await future
        except asyncio.CancelledError:
            self.server.withdraw(pending)
            raise

    def release(self) -> None:
        """Let this client's control hold go now: the next command of lower
        priority can win again."""
        self.server.release_control(self)

    def disconnect(self) -> None:
        """Leave the server; pending commands of this client are refused (and its
        control hold ends)."""
        self.server.disconnect_client(self)

    @property
    def state(self) -> RobotState | None:
        """The robot's last known state (the server's, read-only)."""
        return self.server.state

    @property
    def history(self) -> tuple[Decision, ...]:
        return self.server.history


class Lock:
    """While engaged, refuses every command of lower priority than ``priority``.

    A heartbeat lock (``Server.lock(..., timeout=s)``) is engaged whenever it was
    not renewed within ``timeout``: :meth:`renew` is its heartbeat (a dead-man
    button held), :meth:`release` removes it for good."""

    __slots__ = ("_entry", "server")

    def __init__(self, server: ServerPort, entry: LockEntry) -> None:
        self.server = server
        self._entry = entry

    priority: _Read[int] = _Read()
    owner: _Read[str] = _Read()
    engaged: _Read[bool] = _Read("Engaged now (as of the server's last event).")
    timeout: _Read[float | None] = _Read("A heartbeat lock's timeout; None: a plain lock.")

    def renew(self) -> None:
        """A heartbeat lock's heartbeat: released for the next ``timeout`` seconds
        (``LockError`` for a plain lock, or one released)."""
        self.server.renew_lock(self)

    def release(self) -> None:
        self.server.release_lock(self)

    def __enter__(self) -> Lock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


class Hold:
    """Asks the arbiter to wait before deciding (see ``Server.hold``)."""

    __slots__ = ("_open", "_server")

    def __init__(self, server: ServerPort) -> None:
        self._server = server
        self._open = True

    def release(self) -> None:
        if self._open:
            self._open = False
            self._server.release_hold()

    def __enter__(self) -> Hold:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


class EmergencyExit:
    """An emergency exit: it bypasses the server's decisions and stops the robot
    directly.

    :meth:`trigger` calls the robot's ``stop`` at once, whatever the arbiter is
    doing.  The only thing it does first is raise the emergency flag (a counter: no
    motion command is executed while any exit is triggered, so none can slip in
    while the stop is on its way).  Only after the stop does it refuse the pending
    motion commands, log and announce, so its latency does not depend on how many
    commands are pending, who subscribes or the log level.  :meth:`release` lets
    motion resume.
    """

    __slots__ = ("_entry", "server")

    def __init__(self, server: ServerPort, entry: ExitEntry) -> None:
        self.server = server
        self._entry = entry

    name: _Read[str] = _Read()
    triggered: _Read[bool] = _Read()
    reason: _Read[str] = _Read("The reason given at the last trigger.")
    count: _Read[int] = _Read("How many times it was triggered.")

    async def trigger(self, reason: str = "") -> None:
        """Stop the robot now.

        A stop that raises or does not answer within ``stop_timeout`` is logged and
        announced (a ``stop-failed`` notice), and then raises ``RobotError``; the
        exit stays triggered either way, and pending motion is refused."""
        await self.server.trigger_exit(self, reason)

    def release(self) -> None:
        self.server.release_exit(self)


class Unsubscribes(Protocol):
    """What a :class:`Subscription` is closed through: a local server, or a remote
    one's client side (:class:`~commanding_sensors.remote.RemoteServer`)."""

    def unsubscribe(self, subscription: Subscription) -> None: ...


class Subscription:
    """An async iterator over the server's records (``ServerRecord``).

    It never slows the server: when it falls more than ``subscriber_queue`` records
    behind, the oldest are dropped and counted in ``dropped``.  It ends when the
    server stops or when :meth:`close` is called.
    """

    def __init__(self, server: Unsubscribes, size: int) -> None:
        self._server = server
        self._queue: deque[ServerRecord | None] = deque()
        self._size = size
        self._ready = asyncio.Event()
        self.dropped = 0
        self.closed = False

    def push(self, record: ServerRecord | None) -> None:
        """Called by the server for each record (``None``: the end)."""
        if len(self._queue) >= self._size:
            self._queue.popleft()
            self.dropped += 1
        self._queue.append(record)
        self._ready.set()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._server.unsubscribe(self)
            self.push(None)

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
