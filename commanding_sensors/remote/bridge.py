"""The server on Zenoh: :class:`ServeBridge` exposes a running
:class:`~commanding_sensors.server.Server` (and its sensor hub's frames) to clients
in other processes and on other machines.

::

    async with Server(robot) as server, SensorHub(server) as hub, ServeBridge(server, hub=hub):
        ...  # local clients run as ever; remote ones connect with RemoteServer

What it guarantees
------------------
- **Presence.**  A remote client holds a liveliness token (``P/clients/NAME``);
  the bridge connects a client only while its token is there, and disconnects it
  the moment the token goes (closed, killed: at once; frozen or cut off: after
  the lease).  Its pending commands are refused, as for any disconnect.
- **Identity.**  Every request names its client; a request for a client that is
  not connected through this bridge, or with a malformed payload, gets a
  :class:`~.wire.Refusal` that says why.  Nothing a peer sends raises in the server.
- **At most once.**  Each submission carries an id chosen by its client; a
  submission seen again (a retry) gets the verdict of the first, never a second
  execution.  The table of ids is bounded (``dedup_size``, oldest forgotten first).
- **Stream settings as locally.**  A remote client's hold and limits (in its
  :class:`~.wire.Connect`) go to ``Server.connect``; a refusal for an error a
  local client would catch (over its limits, beyond the robot's, a lock that
  cannot be renewed) names that error's class, so the remote side raises it.
  A remote client's locks are its own: its plain locks are released when it
  goes, its heartbeat locks stay (unrenewed, they engage: a dead-man button let
  go) until its name connects again and takes them back, or the bridge closes.
- **Losing the session stops the robot.**  If the bridge's Zenoh session ends
  (closed under it, Zenoh's runtime gone) while the bridge runs, it triggers the
  ``zenoh`` emergency exit and disconnects every remote client.  The exit stays
  triggered: local clients cannot move the robot again until someone releases
  ``server.emergency_exit("zenoh")``, because the remote side may be where the
  operator and the emergency button are, and nobody there can see or stop it.
- **Zenoh never blocks the loop.**  Zenoh's threads only parse payloads and queue
  work on the loop; replies and publications are sent with congestion control
  *drop* (a lost reply is a client's timeout and retry, never a stalled server);
  opening and closing the session run in a thread, bounded in time.

Decisions across the wire
-------------------------
Locally the hub holds the arbiter until every subscriber has reacted to a frame,
so the commands reacting to one reading are decided together.  The bridge is one
more subscriber of the hub: it publishes the frame, then waits (at most
``react_timeout``) until every remote *reactor* (a client connected with
``reactor=True``, as :class:`~.client.RemoteHub` connects them) has reacted, by a
submission for that frame or a :class:`~.wire.Reacted`.  On a virtual-time loop
(:mod:`commanding_sensors.clock`) the clock must not move while a remote reactor
thinks, so there the bridge waits in the loop's own thread: a remote experiment
runs in lockstep, as fast as its clients react, and as reproducibly.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import itertools
import logging
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING

import zenoh
from pydantic import BaseModel

from .. import clock
from ..commands import Verdict
from ..errors import CommandingSensorsError
from ..robot import CommandOutOfLimits, RobotError
from ..server import Client, ClientLimitExceeded, Lock, LockError, Notice, Server, ServerRecord
from .session import (
    DEFAULT_ENDPOINT,
    ZenohSettings,
    close_session,
    open_session,
    to_loop,
    undeclare,
)
from .wire import (
    Answer,
    ClientInfo,
    Connect,
    Connected,
    Disconnect,
    Done,
    ExitReply,
    FrameMessage,
    Keys,
    LockReply,
    LockRequest,
    Reacted,
    Refusal,
    Refused,
    Release,
    ReleaseControl,
    RenewLock,
    Request,
    SetPriority,
    Snapshot,
    SnapshotReply,
    Status,
    Submit,
    Trigger,
    Unlock,
    WireError,
    Withdraw,
    decode,
    decode_request,
    encode,
)

if TYPE_CHECKING:
    from ..sensing import Readings, SensorHub

__all__ = ["SESSION_EXIT", "ServeBridge"]

logger = logging.getLogger("commanding_sensors.remote")

SESSION_EXIT = "zenoh"
"""The emergency exit the bridge triggers when it loses its Zenoh session."""

_STATUS_EVENTS = frozenset(
    {"connect", "disconnect", "priority", "control", "idle", "lock", "unlock", "emergency",
     "release", "stop", "hold", "hold-end"}
)  # fmt: skip
_STATUS_EVERY = 0.1  # s of loop time: the most often a verdict republishes the status
_LOCKS_PER_CLIENT = 8  # a remote client's locks at most (bounded memory)
_TYPED: tuple[tuple[type[Exception], Refused], ...] = (
    (ClientLimitExceeded, "ClientLimitExceeded"),  # first: it is a CommandOutOfLimits too
    (CommandOutOfLimits, "CommandOutOfLimits"),
    (LockError, "LockError"),
)
"""The library's errors a refusal names, so the remote side raises the same class."""


def _refusal(op: str, error: Exception) -> Refusal:
    """The refusal that stands for ``error``: its message, and its class if a
    local client would catch that class."""
    for kind, name in _TYPED:
        if isinstance(error, kind):
            return Refusal(op=op, reason=str(error), error=name)
    return Refusal(op=op, reason=str(error))


def _reply(query: zenoh.Query, key: str, message: BaseModel) -> None:
    """Answer ``query`` and finish it (from any thread; never raises)."""
    try:
        query.reply(key, encode(message))
    except zenoh.ZError as error:
        logger.debug("a reply could not be sent: %s", error)
    finally:
        with contextlib.suppress(zenoh.ZError):
            query.drop()


class _Remote:
    """A client connected through the bridge, and where its answers go."""

    __slots__ = ("answers", "client", "reactor")

    def __init__(self, client: Client, reactor: bool, answers: zenoh.Publisher) -> None:
        self.client = client
        self.reactor = reactor
        self.answers = answers


Answering = Callable[[BaseModel], None]
"""Sends the verdict (or a refusal) of one submission back the way it came."""


class _Entry:
    """One submission as the dedup table keeps it: its verdict once known, and
    who is still waiting for it (the first sending and any retries)."""

    __slots__ = ("future", "verdict", "waiting")

    def __init__(self, future: asyncio.Future[Verdict], answer: Answering) -> None:
        self.future = future
        self.waiting = [answer]
        self.verdict: BaseModel | None = None
        future.add_done_callback(self._answered)

    def add(self, answer: Answering) -> None:
        if self.verdict is not None:
            answer(self.verdict)
        else:
            self.waiting.append(answer)

    def _answered(self, future: asyncio.Future[Verdict]) -> None:
        if future.cancelled():
            self.verdict = Refusal(op="submit", reason="withdrawn: its client stopped waiting")
        else:
            self.verdict = future.result()
        waiting, self.waiting = self.waiting, []
        for answer in waiting:
            answer(self.verdict)


class _Reactions:
    """Which remote reactors have yet to react to the frame just published.

    Updated from Zenoh's threads (a reaction is noted after its submission was
    queued on the loop, so the submission is pending before the hold is
    released); waited for on the loop, or in the loop's thread on virtual time."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._seq = 0
        self._waiting: set[str] = set()
        self._done = threading.Event()
        self._notify: Callable[[], None] | None = None

    def expect(self, seq: int, names: Iterable[str], notify: Callable[[], None]) -> None:
        with self._lock:
            self._seq = seq
            self._waiting = set(names)
            self._done.clear()
            self._notify = notify

    def saw(self, name: str, seq: int | None) -> None:
        with self._lock:
            if seq != self._seq or name not in self._waiting:
                return
            self._waiting.discard(name)
            if self._waiting:
                return
            self._done.set()
            notify, self._notify = self._notify, None
        if notify is not None:
            notify()

    def forget(self, name: str) -> None:
        self.saw(name, self._seq)

    def wait_in_thread(self, timeout: float) -> bool:
        return self._done.wait(timeout)


class ServeBridge:
    """Exposes ``server`` on Zenoh under ``prefix`` (default
    ``commanding_sensors/<robot_name>``); with ``hub``, its frames too.

    ``settings`` default to listening on ``tcp/127.0.0.1:7447`` in peer mode, no
    multicast, a 1 s lease.  ``react_timeout``: the longest wait (s) for remote
    reactors after each frame; ``dedup_size``: submission ids remembered;
    ``max_clients``: remote clients at most.  See the module's docstring for
    what it guarantees.
    """

    def __init__(
        self,
        server: Server,
        *,
        hub: SensorHub | None = None,
        prefix: str | None = None,
        settings: ZenohSettings | None = None,
        robot_name: str = "sim",
        react_timeout: float = 0.05,
        dedup_size: int = 4096,
        max_clients: int = 64,
    ) -> None:
        self.server = server
        self.hub = hub
        self.robot_name = robot_name
        self.keys = Keys(prefix if prefix is not None else f"commanding_sensors/{robot_name}")
        self.settings = settings or ZenohSettings(listen=(DEFAULT_ENDPOINT,))
        self.react_timeout = react_timeout
        self.dedup_size = dedup_size
        self.max_clients = max_clients
        self.remote: dict[str, _Remote] = {}
        """The remote clients connected now, by name."""
        self.present: set[str] = set()
        """The names whose liveliness token the bridge sees."""
        self.lost = False
        """True once the bridge lost its Zenoh session while running."""
        self.refusals = 0
        """Requests refused (unknown clients, malformed payloads, ...)."""
        self.duplicates = 0
        """Submissions seen again (retries), answered with the first one's verdict."""
        self._dedup: OrderedDict[tuple[str, str], _Entry] = OrderedDict()
        self._locks: dict[int, Lock] = {}
        """The remote clients' locks, by the number the bridge gave each; a lock's
        ``owner`` is its client's name."""
        self._lock_ids = itertools.count(1)
        self._reactions = _Reactions()
        self._reacted = asyncio.Event()
        self._connected = asyncio.Event()
        self._session: zenoh.Session | None = None
        self._entities: list[object] = []
        self._closing = False
        self._tasks: asyncio.TaskGroup | None = None
        self._status_at = -1.0
        self._records_due: list[bytes] = []
        """The records of this loop turn, encoded, and the answers due after them:
        sent by :meth:`_flush_out` at the end of the turn (so bounded by what one
        turn produces)."""
        self._answers_due: list[tuple[str, str, BaseModel]] = []
        self._flush_queued = False
        self._listening = {"records": False, "frames": False, "status": False}
        self._readings: Readings | None = None

    # ------------------------------------------------------------------ lifecycle

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError("the bridge is not running")
        return self._session

    @property
    def endpoints(self) -> tuple[str, ...]:
        """Where it listens."""
        return self.settings.listen

    async def __aenter__(self) -> ServeBridge:
        self._loop = loop = asyncio.get_running_loop()
        session = self._session = await open_session(self.settings)
        keys = self.keys
        try:
            self._records_out = session.declare_publisher(
                keys.records, congestion_control=zenoh.CongestionControl.DROP
            )
            self._status_out = session.declare_publisher(
                keys.status, congestion_control=zenoh.CongestionControl.DROP
            )
            self._frames_out = session.declare_publisher(
                keys.frames, congestion_control=zenoh.CongestionControl.DROP, express=True
            )
            self._entities += [self._records_out, self._status_out, self._frames_out]
            for what, publisher in (
                ("records", self._records_out),
                ("status", self._status_out),
                ("frames", self._frames_out),
            ):
                self._entities.append(publisher.declare_matching_listener(self._matching(what)))
            self._entities.append(
                session.declare_queryable(
                    keys.rpc, zenoh.handlers.Callback(self._on_query, indirect=False)
                )
            )
            self._entities.append(
                session.declare_subscriber(
                    keys.submit, zenoh.handlers.Callback(self._on_submit, indirect=False)
                )
            )
            self._entities.append(
                session.declare_subscriber(
                    keys.reacted, zenoh.handlers.Callback(self._on_reacted, indirect=False)
                )
            )
            self._entities.append(
                session.liveliness().declare_subscriber(
                    keys.clients,
                    zenoh.handlers.Callback(
                        self._on_presence,
                        lambda: to_loop(loop, self._session_ended)(None),
                        indirect=False,
                    ),
                    history=True,
                )
            )
            self._entities.append(session.liveliness().declare_token(keys.server))
            self._tasks = await asyncio.TaskGroup().__aenter__()
            self._records = self.server.subscribe()
            self._tasks.create_task(self._pump_records(), name="zenoh-records")
            if self.hub is not None:
                self.serve_frames(self.hub)
        except BaseException:
            self._closing = True
            undeclare(*reversed(self._entities))
            await close_session(session)
            raise
        logger.info("serving %s on Zenoh at %s", keys.prefix, ", ".join(self.endpoints))
        self.publish_status()
        return self

    async def __aexit__(self, *exc: object) -> None:
        self._closing = True
        for name in list(self.remote):
            self._disconnect(name, "the bridge is closing")
        for lock in self._locks.values():  # nobody can renew them any more
            lock.release()
        self._locks.clear()
        self._records.close()
        if self._readings is not None:
            self._readings.close()
        try:
            if self._tasks is not None:
                await self._tasks.__aexit__(None, None, None)
        finally:
            undeclare(*reversed(self._entities))
            self._entities.clear()
            if self._session is not None:
                await close_session(self._session)

    def serve_frames(self, hub: SensorHub) -> None:
        """Publish ``hub``'s frames from now on (given at construction, from the
        start); for a hub entered after the bridge."""
        if self._tasks is None or self._readings is not None:
            raise RuntimeError("serve_frames: the bridge is not running, or serves frames already")
        self.hub = hub
        self._readings = hub.subscribe("zenoh bridge")
        self._tasks.create_task(self._pump_frames(self._readings), name="zenoh-frames")

    async def wait_for_clients(self, count: int) -> None:
        """Return once ``count`` remote clients are connected (no timer: it waits
        on the network alone, so it may be used on a virtual-time loop)."""
        while len(self.remote) < count:
            self._connected.clear()
            await self._connected.wait()

    def _matching(self, what: str) -> zenoh.handlers.Callback[zenoh.MatchingStatus]:
        def changed(status: zenoh.MatchingStatus) -> None:
            self._listening[what] = status.matching

        return zenoh.handlers.Callback(changed, indirect=False)

    def _session_ended(self, _: object) -> None:
        """The liveliness subscriber was dropped: the session has ended."""
        if self._closing:
            return
        self.lost = True
        logger.critical("the Zenoh session ended while serving; stopping the robot")
        for name in list(self.remote):
            self._disconnect(name, "the server lost its Zenoh session")
        exit = self.server.emergency_exit(SESSION_EXIT)
        if self._tasks is not None:
            self._tasks.create_task(self._trigger(exit.name, "the server lost its Zenoh session"))

    # ------------------------------------------------------------------ Zenoh's threads

    def _on_query(self, query: zenoh.Query) -> None:
        """A request (on a Zenoh thread): parse it here, carry it out on the loop."""
        try:
            payload = query.payload
            request = decode_request(payload.to_bytes() if payload is not None else None)
        except WireError as error:
            self.refusals += 1
            _reply(query, self.keys.rpc, Refusal(op="?", reason=str(error)))
            return
        except Exception:  # never into Zenoh's thread
            logger.exception("a request could not be read")
            _reply(query, self.keys.rpc, Refusal(op="?", reason="the request could not be read"))
            return
        try:
            self._loop.call_soon_threadsafe(self._handle, request, query)
        except RuntimeError:  # the loop has closed
            _reply(query, self.keys.rpc, Refusal(op=request.op, reason="the server has stopped"))
            return
        if isinstance(request, Submit) and request.frame is not None:
            self._reactions.saw(request.client, request.frame)

    def _on_submit(self, sample: zenoh.Sample) -> None:
        """A published submission (on a Zenoh thread): as :meth:`_on_query`."""
        try:
            request = decode(Submit, sample.payload.to_bytes(), "submit")
        except WireError as error:  # no client to answer: it times out there
            self.refusals += 1
            logger.debug("%s", error)
            return
        with contextlib.suppress(RuntimeError):  # the loop has closed
            self._loop.call_soon_threadsafe(self._published, request)
        if request.frame is not None:
            self._reactions.saw(request.client, request.frame)

    def _on_reacted(self, sample: zenoh.Sample) -> None:
        try:
            reacted = decode(Reacted, sample.payload.to_bytes(), "reacted")
        except WireError as error:
            logger.debug("%s", error)
            return
        self._reactions.saw(reacted.client, reacted.frame)

    def _on_presence(self, sample: zenoh.Sample) -> None:
        name = self.keys.client_of(str(sample.key_expr))
        if name is not None:
            there = sample.kind is zenoh.SampleKind.PUT
            with contextlib.suppress(RuntimeError):
                self._loop.call_soon_threadsafe(self._presence, name, there)
            if not there:
                self._reactions.forget(name)

    # ------------------------------------------------------------------ the loop

    def _presence(self, name: str, there: bool) -> None:
        if there:
            self.present.add(name)
            return
        self.present.discard(name)
        if name in self.remote:
            logger.warning("remote client %s: its presence ended; disconnecting it", name)
            self._disconnect(name, "its presence ended")

    def _disconnect(self, name: str, why: str) -> None:
        remote = self.remote.pop(name, None)
        if remote is not None:
            logger.info("remote client %s disconnected: %s", name, why)
            remote.client.disconnect()  # its refusals go out by session.put
            undeclare(remote.answers)
            self._reactions.forget(name)
            for number, lock in list(self._locks.items()):
                if lock.owner == name and lock.timeout is None:
                    lock.release()  # a plain lock goes with its owner
                    del self._locks[number]
            # its heartbeat locks stay: nobody renews them, so they engage (a
            # dead-man button let go); the same name connecting again may take
            # them back (see _lock)

    def _published(self, request: Submit) -> None:
        """A published submission, on the loop: answered on ``P/answers/NAME``."""
        answer = functools.partial(self._answer_to, request.client, request.submission)
        try:
            if self._closing or not self.server.running:
                self.refusals += 1
                answer(Refusal(op="submit", reason="the server is not running"))
            else:
                self._submit(request, answer)
        except (CommandingSensorsError, ValueError, TypeError, KeyError) as error:
            self.refusals += 1
            answer(_refusal("submit", error))
        except Exception as error:
            logger.exception("a submission failed")
            answer(Refusal(op="submit", reason=f"the server failed: {error!r}"))

    def _answer_to(self, client: str, submission: str, reply: BaseModel) -> None:
        """Answer a published submission at the end of this loop turn, after the
        turn's records (see :meth:`_flush_out`)."""
        self._answers_due.append((client, submission, reply))
        self._queue_flush()

    def _send_answer(self, client: str, submission: str, reply: BaseModel) -> None:
        assert isinstance(reply, Verdict | Refusal)
        payload = encode(Answer(submission=submission, reply=reply))
        remote = self.remote.get(client)
        try:
            if remote is not None:
                remote.answers.put(payload)
            elif self._session is not None and not self._closing:  # gone, or never known
                self._session.put(
                    self.keys.answers(client),
                    payload,
                    congestion_control=zenoh.CongestionControl.DROP,
                )
        except zenoh.ZError as error:
            logger.debug("an answer was not sent: %s", error)

    def _refuse(self, query: zenoh.Query, op: str, reason: str | Exception) -> None:
        self.refusals += 1
        refusal = (
            _refusal(op, reason) if isinstance(reason, Exception) else Refusal(op=op, reason=reason)
        )
        _reply(query, self.keys.rpc, refusal)

    def _handle(self, request: Request, query: zenoh.Query) -> None:
        """Carry out one request; whatever goes wrong is a refusal, never a raise."""
        try:
            if self._closing or not self.server.running:
                self._refuse(query, request.op, "the server is not running")
            elif isinstance(request, Submit):
                self._submit(request, functools.partial(_reply, query, self.keys.rpc))
            elif isinstance(request, Connect):
                assert self._tasks is not None
                self._tasks.create_task(self._connect(request, query))
            elif isinstance(request, Trigger):
                assert self._tasks is not None
                self._tasks.create_task(self._trigger(request.exit, request.reason, query))
            else:
                _reply(query, self.keys.rpc, self._answer(request))
        except (CommandingSensorsError, ValueError, TypeError, KeyError) as error:
            self._refuse(query, request.op, error)
        except Exception as error:
            logger.exception("a %s request failed", request.op)
            self._refuse(query, request.op, f"the server failed: {error!r}")

    def _unknown(self, name: str) -> str | None:
        """Why ``name`` may not act, or ``None`` if it may."""
        if name not in self.remote:
            return (
                f"unknown client {name!r}: not connected through this server's Zenoh bridge "
                "(connect first, holding its liveliness token)"
            )
        if name not in self.present:
            return f"client {name!r} holds no liveliness token"
        return None

    def _submit(self, request: Submit, answer: Answering) -> None:
        key = (request.client, request.submission)
        entry = self._dedup.get(key)
        if entry is not None:  # a retry: the first one's verdict, never a second run
            self.duplicates += 1
            entry.add(answer)
            return
        why = self._unknown(request.client)
        if why is not None:
            self.refusals += 1
            answer(Refusal(op="submit", reason=why))
            return
        client = self.remote[request.client].client
        future = client.submit_nowait(
            request.command, priority=request.priority, release=request.release
        )
        self._dedup[key] = _Entry(future, answer)
        while len(self._dedup) > self.dedup_size:
            self._dedup.popitem(last=False)

    def _answer(self, request: Request) -> BaseModel:
        """The reply to a request carried out at once."""
        server = self.server
        if isinstance(request, Snapshot):
            return SnapshotReply(status=self.status(), history=server.history)
        if isinstance(request, Release):
            exit = server.emergency_exit(request.exit)
            exit.release()
            return ExitReply(exit=exit.name, triggered=exit.triggered, count=exit.count)
        assert isinstance(
            request, Withdraw | SetPriority | ReleaseControl | LockRequest | RenewLock | Unlock
            | Disconnect
        )  # fmt: skip
        why = self._unknown(request.client)
        if why is not None and not (
            isinstance(request, Disconnect) and request.client in self.remote
        ):
            return Refusal(op=request.op, reason=why)
        if isinstance(request, Withdraw):
            entry = self._dedup.get((request.client, request.submission))
            if entry is not None and not entry.future.done():
                entry.future.cancel()  # the server withdraws it if not yet decided
            return Done(op="withdraw")
        if isinstance(request, SetPriority):
            server.set_priority(request.client, request.priority)
            return Done(op="priority", detail=str(request.priority))
        if isinstance(request, ReleaseControl):
            self.remote[request.client].client.release()
            return Done(op="release-control")
        if isinstance(request, LockRequest):
            return self._lock(request)
        if isinstance(request, RenewLock | Unlock):
            lock = self._locks.get(request.lock)
            if lock is None or lock.owner != request.client:
                return Refusal(
                    op=request.op,
                    reason=f"client {request.client!r} holds no lock {request.lock}",
                    error="LockError",
                )
            if isinstance(request, RenewLock):
                lock.renew()
                return self._lock_reply(request.lock, lock)
            lock.release()
            del self._locks[request.lock]
            return self._lock_reply(request.lock, lock, released=True)
        self._disconnect(request.client, "it asked to")
        return Done(op="disconnect")

    def _lock(self, request: LockRequest) -> BaseModel:
        """A lock for a remote client.  A lock it holds already at the same priority
        with the same timeout (one it left behind when it was last connected, or
        asked for twice) is handed back, not doubled."""
        mine = [(n, lock) for n, lock in self._locks.items() if lock.owner == request.client]
        for number, lock in mine:
            if lock.priority == request.priority and lock.timeout == request.timeout:
                return self._lock_reply(number, lock)
        if len(mine) >= _LOCKS_PER_CLIENT:
            return Refusal(
                op="lock",
                reason=f"client {request.client!r} holds {_LOCKS_PER_CLIENT} locks already",
                error="LockError",
            )
        lock = self.server.lock(request.priority, request.client, timeout=request.timeout)
        number = next(self._lock_ids)
        self._locks[number] = lock
        return self._lock_reply(number, lock)

    @staticmethod
    def _lock_reply(number: int, lock: Lock, *, released: bool = False) -> LockReply:
        return LockReply(
            lock=number,
            priority=lock.priority,
            owner=lock.owner,
            timeout=lock.timeout,
            engaged=lock.engaged,
            released=released,
        )

    async def _connect(self, request: Connect, query: zenoh.Query) -> None:
        name = request.client
        try:
            if name not in self.present and not await self._confirm_presence(name):
                token = self.keys.client(name)
                why = f"client {name!r} holds no liveliness token ({token}): declare it first"
                self._refuse(query, "connect", why)
                return
            if len(self.remote) >= self.max_clients:
                self._refuse(query, "connect", f"too many remote clients ({self.max_clients})")
                return
            client = self.server.connect(
                name,
                request.priority,
                hold=request.hold,
                max_speed=request.max_speed,
                max_turn_rate=request.max_turn_rate,
                clamp=request.clamp,
            )
        except (CommandingSensorsError, ValueError) as error:
            self._refuse(query, "connect", error)
            return
        self.present.add(name)
        answers = self.session.declare_publisher(
            self.keys.answers(name), congestion_control=zenoh.CongestionControl.DROP, express=True
        )
        self.remote[name] = _Remote(client, request.reactor, answers)
        self._connected.set()
        logger.info("remote client %s: client %d (priority %d)", name, client.id, client.priority)
        connected = Connected(
            client=name,
            client_id=client.id,
            priority=client.priority,
            hold=client.hold,
            max_speed=client.max_speed,
            max_turn_rate=client.max_turn_rate,
            clamp=client.clamp,
        )
        _reply(query, self.keys.rpc, connected)

    async def _confirm_presence(self, name: str) -> bool:
        """Ask Zenoh whether ``name``'s token exists (its announcement may still be
        on its way when the connect request arrives)."""
        found: asyncio.Future[bool] = self._loop.create_future()

        def settle(value: bool) -> None:
            if not found.done():
                found.set_result(value)

        queued = to_loop(self._loop, settle)

        def replied(reply: zenoh.Reply) -> None:
            queued(reply.ok is not None)

        limit = self.settings.lease
        self.session.liveliness().get(
            self.keys.client(name),
            zenoh.handlers.Callback(replied, lambda: queued(False), indirect=False),
            timeout=limit,
        )
        if clock.is_virtual(self._loop):
            return await found  # (a loop timer would come due at once; Zenoh's bounds it)
        try:
            async with asyncio.timeout(2 * limit):  # should Zenoh never call back
                return await found
        except TimeoutError:
            return False

    async def _trigger(self, name: str, reason: str, query: zenoh.Query | None = None) -> None:
        exit = self.server.emergency_exit(name)
        stopped = True
        try:
            await exit.trigger(reason or "a remote emergency exit")
        except RobotError:
            stopped = False
        except (CommandingSensorsError, ValueError) as error:
            if query is not None:
                self._refuse(query, "trigger", str(error))
            return
        if query is not None:
            _reply(query, self.keys.rpc, ExitReply(exit=exit.name, triggered=exit.triggered,
                   count=exit.count, stopped=stopped, reason=exit.reason))  # fmt: skip

    # ------------------------------------------------------------------ publishing

    def status(self) -> Status:
        server = self.server
        return Status(
            time=self._loop.time(),
            robot=self.robot_name,
            state=server.state,
            control=server.control,
            emergency=server.emergency,
            lock=server.lock_priority,
            decisions=server.decision_count,
            pending=server.pending_count,
            clients=tuple(
                ClientInfo(
                    name=c.name,
                    id=c.id,
                    priority=c.priority,
                    accepted=c.accepted,
                    rejected=c.rejected,
                    remote=c.name in self.remote,
                    hold=c.hold,
                    holding=c.holding,
                )
                for c in server.clients
            ),
        )

    def publish_status(self) -> None:
        self._status_at = self._loop.time()
        if self._listening["status"]:
            self._put(self._status_out, encode(self.status()))

    @staticmethod
    def _put(publisher: zenoh.Publisher, payload: bytes) -> None:
        try:
            publisher.put(payload)
        except zenoh.ZError as error:
            logger.debug("a publication was not sent: %s", error)

    def _queue_flush(self) -> None:
        if not self._flush_queued:
            self._flush_queued = True
            self._loop.call_soon(self._flush_out)

    def _flush_out(self) -> None:
        """Send what this loop turn produced: its records as one message on
        ``P/records``, then the answers to published submissions.

        The server queues a verdict's records (its own, its decision's) as it
        answers it, so they and the answer are all due in the same turn.  One
        message for the records, not one each, costs one send here and one
        callback (holding the GIL) at each remote client; and with the answer
        sent last, nothing more for its command reaches the client while it is
        sending its next one."""
        self._flush_queued = False
        records, self._records_due = self._records_due, []
        if records:
            self._put(self._records_out, b"\n".join(records))
        answers, self._answers_due = self._answers_due, []
        for client, submission, reply in answers:
            self._send_answer(client, submission, reply)

    async def _pump_records(self) -> None:
        """Every verdict, decision and notice out on ``P/records`` (those of one
        loop turn in one message, see :meth:`_flush_out`); the status after each
        change of who is connected or in control (and at most every 0.1 s after
        verdicts)."""
        record: ServerRecord
        async for record in self._records:
            if self._listening["records"]:
                self._records_due.append(encode(record))
                self._queue_flush()
            if (
                isinstance(record, Notice) and record.event in _STATUS_EVENTS
            ) or self._loop.time() - self._status_at >= _STATUS_EVERY:
                self.publish_status()

    async def _pump_frames(self, readings: Readings) -> None:
        """Each frame of the hub out on ``P/frames``; then wait for the remote
        reactors' reactions (see the module's docstring)."""
        virtual = clock.is_virtual(self._loop)
        notify = to_loop(self._loop, lambda _: self._reacted.set())
        async for frame in readings:
            reactors = [name for name, remote in self.remote.items() if remote.reactor]
            if reactors:  # expected before the frame goes out: a reaction may be quick
                self._reacted.clear()
                self._reactions.expect(frame.seq, reactors, lambda: notify(None))
            if self._listening["frames"]:
                self._put(self._frames_out, encode(FrameMessage.of(frame)))
            self.publish_status()
            if not reactors:
                continue
            if virtual:
                # The clock stands still while remote reactors think (lockstep).
                self._reactions.wait_in_thread(self.react_timeout)
                await asyncio.sleep(0)  # their submissions, queued meanwhile, go first
            else:
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(self.react_timeout):
                        await self._reacted.wait()
