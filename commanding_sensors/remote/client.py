"""The client side: :class:`RemoteServer` reaches a server exposed by
:class:`~.bridge.ServeBridge` from another process, and :class:`RemoteHub` runs the
paper's clients (any :class:`~commanding_sensors.frames.Reactor`) on the frames it
publishes.

::

    async with RemoteServer("commanding_sensors/sim") as remote:
        teleop = await remote.connect("teleop", priority=3)
        verdict = await teleop.submit(Command.go_forward(0.2))   # the same Verdict
        print(remote.control, remote.state)
        await remote.emergency_exit("panel").trigger("red button")

    async with RemoteServer(...) as remote, RemoteHub(remote) as hub:
        await hub.attach(CollisionAvoidance())                  # unchanged
        await hub.attach(Navigator())

What differs from a local :class:`~commanding_sensors.server.Client`: connecting,
changing a priority, releasing a control hold, locking (and renewing or releasing
a lock) and triggering an exit are awaited (they cross the network); a command
over its client's limits raises when its verdict is awaited, not at ``submit``;
``state``, ``control``, ``history`` and the counts are the last the server
published; a request that gets no answer within ``timeout`` is sent again
(``retries`` times, with the same submission id, so it is still executed at most
once) and then raises :class:`~.session.RemoteError`.  A request the server
refuses raises :class:`RemoteRefused` with its reason.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import itertools
import logging
import secrets
from collections import deque
from collections.abc import Callable
from typing import TypeVar, cast

import zenoh
from pydantic import BaseModel, ValidationError

from ..commands import PRIORITY_HIGHEST, PRIORITY_LOWEST, Command, Verdict
from ..errors import CommandingSensorsError, explain
from ..frames import Frame, Reactor, Status, notify_attached, notify_detached, status_of
from ..robot import CommandOutOfLimits, RobotState
from ..server import (
    ClientDisconnected,
    ClientLimitExceeded,
    Control,
    Decision,
    LockError,
    Notice,
    ServerRecord,
    Subscription,
)
from . import wire
from .session import (
    DEFAULT_ENDPOINT,
    RemoteError,
    ZenohSettings,
    close_session,
    open_session,
    to_loop,
    undeclare,
)
from .wire import (
    Answer,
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
    Release,
    ReleaseControl,
    RenewLock,
    Reply,
    SetPriority,
    Snapshot,
    SnapshotReply,
    Trigger,
    Unlock,
    WireError,
    Withdraw,
    decode,
    decode_record,
    decode_reply,
    encode,
    encode_submit,
)

__all__ = [
    "RemoteAttached",
    "RemoteClient",
    "RemoteExit",
    "RemoteHub",
    "RemoteLimitExceeded",
    "RemoteLock",
    "RemoteLockError",
    "RemoteOutOfLimits",
    "RemoteRefused",
    "RemoteServer",
    "RemoteSubscription",
]

logger = logging.getLogger("commanding_sensors.remote")


class RemoteRefused(CommandingSensorsError, RuntimeError):
    """The server refused a request; the message is its reason."""


class RemoteLimitExceeded(RemoteRefused, ClientLimitExceeded):
    """A command over its client's own limits, refused at the server: the same
    class (and the same message) as a local client gets at ``submit``."""


class RemoteOutOfLimits(RemoteRefused, CommandOutOfLimits):
    """A command beyond the robot's limits, refused at the server (the local
    client's :class:`~commanding_sensors.robot.CommandOutOfLimits`, same message)."""


class RemoteLockError(RemoteRefused, LockError):
    """A lock request the server refused (the local :class:`LockError`)."""


_REFUSED: dict[str, type[RemoteRefused]] = {
    "ClientLimitExceeded": RemoteLimitExceeded,
    "CommandOutOfLimits": RemoteOutOfLimits,
    "LockError": RemoteLockError,
}


def refused(refusal: Refusal) -> RemoteRefused:
    """The exception a refusal stands for: the local class's remote twin with the
    server's message word for word, else :class:`RemoteRefused` ``op: reason``."""
    kind = _REFUSED.get(refusal.error)
    if kind is not None:
        return kind(refusal.reason)
    return RemoteRefused(f"{refusal.op}: {refusal.reason}")


Returned = Reply | Exception | None
"""What a request comes to: its reply, an exception (an error reply, a bad
payload), or ``None`` (no reply within the timeout)."""

T = TypeVar("T")


def _settle(future: asyncio.Future[Returned], answer: Returned) -> None:
    if not future.done():
        future.set_result(answer)


def _expect(reply: Reply, kind: type[BaseModel]) -> BaseModel:
    if isinstance(reply, Refusal):
        raise refused(reply)
    if not isinstance(reply, kind):
        raise RemoteError(f"expected a {kind.__name__} reply, got {reply!r}")
    return reply


RemoteSubscription = Subscription
"""The server's records as they arrive on ``P/records``: the same bounded queue as a
local subscription (the oldest dropped and counted in ``dropped``), closed through
:meth:`RemoteServer.unsubscribe`; it ends when closed or when the remote server is
left."""


class _Submission:
    """One submission on its way: published on ``P/submit``, published again
    (the same id) if unanswered within the timeout, its verdict or its refusal
    into ``future`` when its :class:`~.wire.Answer` comes."""

    __slots__ = ("attempts", "client", "command", "future", "id", "payload", "timer")

    def __init__(self, client: RemoteClient, id: str, command: Command, payload: bytes) -> None:
        self.client = client
        self.id = id
        self.command = command
        self.payload = payload
        loop = client.remote._loop
        self.future: asyncio.Future[Verdict] = loop.create_future()
        self.future.add_done_callback(self._settled)
        self.attempts = 0
        self.timer: asyncio.TimerHandle | None = None
        client._pending[id] = self
        self._send()

    def _send(self) -> None:
        self.attempts += 1
        remote = self.client.remote
        remote._publish_submit(self.payload)  # first: the timer is not on its path
        self.timer = remote._loop.call_later(remote.timeout, self._unanswered)

    def _unanswered(self) -> None:
        self.timer = None
        if self.future.done():
            return
        remote = self.client.remote
        if self.attempts <= remote.retries:
            self._send()  # the same id: the server runs it at most once
        else:
            self.future.set_exception(
                RemoteError(
                    f"{self.command}: no verdict within {remote.timeout:g} s "
                    f"({self.attempts} attempts)"
                )
            )

    def answered(self, reply: Verdict | Refusal) -> None:
        if self.future.done():
            return
        if isinstance(reply, Verdict):
            self.future.set_result(reply)
        else:
            self.future.set_exception(refused(reply))

    def _settled(self, future: asyncio.Future[Verdict]) -> None:
        if self.timer is not None:
            self.timer.cancel()
            self.timer = None
        client = self.client
        client._settled(self.id)
        if future.cancelled():  # withdraw it at the server, if it is not decided yet
            withdraw = Withdraw(client=client.name, submission=self.id)
            client.remote._send(withdraw, lambda reply: None)


class RemoteClient:
    """A connection to a remote server (from :meth:`RemoteServer.connect`): the
    interface of a local :class:`~commanding_sensors.server.Client`."""

    def __init__(
        self,
        remote: RemoteServer,
        connected: Connected,
        token: zenoh.LivelinessToken,
        answers: object,
    ) -> None:
        self.remote = remote
        self.name = connected.client
        self.id = connected.client_id
        self._priority = connected.priority
        self.hold = connected.hold
        """Seconds it keeps control after each accepted command (as the server set it)."""
        self.max_speed = connected.max_speed
        self.max_turn_rate = connected.max_turn_rate
        self.clamp = connected.clamp
        self.holding = False
        """Whether its control hold is active, as of the server's last status."""
        self._token: zenoh.LivelinessToken | None = token
        self._answers = answers  # the subscriber to P/answers/NAME
        self._pending: dict[str, _Submission] = {}
        self._ids = itertools.count(1)
        self._tag = secrets.token_hex(4)  # submission ids unique across reconnections
        self.connected = True
        self.accepted = 0
        self.rejected = 0

    @property
    def priority(self) -> int:
        """Its default priority (change it with :meth:`set_priority`)."""
        return self._priority

    def __repr__(self) -> str:
        return f"RemoteClient({self.name!r}, id={self.id}, priority={self.priority})"

    def submit_nowait(
        self,
        command: Command,
        *,
        priority: int | None = None,
        release: bool = False,
        frame: int | None = None,
    ) -> asyncio.Future[Verdict]:
        """Submit ``command`` and return at once a future of its verdict.
        Cancelling the future before its decision withdraws the command.
        ``release``: its answer ends this client's control hold.  ``frame``: the
        sequence number of the frame it reacts to (a reactor's).  A command over
        this client's limits (or the robot's) fails with
        :class:`RemoteLimitExceeded` (:class:`RemoteOutOfLimits`), the local
        error's class, when its answer comes."""
        if not isinstance(command, Command):
            raise TypeError(f"command: expected a Command, got {command!r}")
        if not self.connected:
            raise ClientDisconnected(f"client {self.name!r} is disconnected")
        if priority is not None and not (
            type(priority) is int and PRIORITY_HIGHEST <= priority <= PRIORITY_LOWEST
        ):
            raise WireError(
                f"priority: expected a whole number from {PRIORITY_HIGHEST} to "
                f"{PRIORITY_LOWEST}, got {priority!r}"
            )
        if frame is not None and type(frame) is not int:
            raise TypeError(f"frame: expected a frame's sequence number, got {frame!r}")
        if type(release) is not bool:
            raise TypeError(f"release: expected True or False, got {release!r}")
        # Encoded here, not through a Submit model: this is every command's path
        # (the server validates the payload as a Submit).
        id = f"{self._tag}-{next(self._ids)}"
        payload = encode_submit(self.name, id, command, priority, frame, release)
        return _Submission(self, id, command, payload).future

    async def submit(
        self, command: Command, *, priority: int | None = None, release: bool = False
    ) -> Verdict:
        """Submit ``command`` and wait for its verdict (cancelled before its
        decision, the command is withdrawn).  ``release``: let the control hold go
        once it is answered (``submit(Command.stop(), release=True)``)."""
        return await self.submit_nowait(command, priority=priority, release=release)

    async def release(self) -> None:
        """Let this client's control hold go now (awaited: it crosses the network)."""
        if not self.connected:
            raise ClientDisconnected(f"client {self.name!r} is disconnected")
        _expect(await self.remote._request(ReleaseControl(client=self.name)), Done)
        self.holding = False

    async def lock(
        self,
        priority: int,
        *,
        timeout: float | None = None,  # noqa: ASYNC109 (the lock's heartbeat, not the call's)
    ) -> RemoteLock:
        """A lock at ``priority`` owned by this client (see :meth:`RemoteServer.lock`)."""
        return await self.remote.lock(priority, self.name, timeout=timeout)

    def reacted(self, frame: int) -> None:
        """Tell the server this client has no command for frame ``frame`` (so it
        need not wait for one before deciding)."""
        if self.connected:
            self.remote._publish_reacted(Reacted(client=self.name, frame=frame))

    async def set_priority(self, priority: int) -> None:
        """Change its default priority at the server."""
        await self.remote.set_priority(self.name, priority)

    def disconnect(self) -> None:
        """Leave the server: its liveliness token goes, and the server disconnects
        it at once (its pending commands are refused, and their verdicts still
        come back)."""
        self.connected = False
        token, self._token = self._token, None
        if token is not None:
            undeclare(token)
        self.remote._clients.pop(self.name, None)
        if not self._pending:
            self._close()

    def _answer(self, answer: Answer) -> None:
        submission = self._pending.get(answer.submission)
        if submission is not None:
            submission.answered(answer.reply)

    def _settled(self, submission: str) -> None:
        self._pending.pop(submission, None)
        if not self.connected and not self._pending:
            self._close()

    def _close(self) -> None:
        answers, self._answers = self._answers, None
        undeclare(answers)
        self.remote._answering.pop(self.name, None)

    @property
    def state(self) -> RobotState | None:
        return self.remote.state

    @property
    def history(self) -> tuple[Decision, ...]:
        return self.remote.history


class RemoteLock:
    """A lock at a remote server (from :meth:`RemoteServer.lock`), owned by one of
    this process's clients: while engaged it refuses every command of lower
    priority.  A heartbeat lock (``timeout``) is engaged whenever :meth:`renew`
    was not called within ``timeout``; ``engaged`` is as of the last reply."""

    def __init__(self, remote: RemoteServer, reply: LockReply) -> None:
        self.remote = remote
        self.id = reply.lock
        self.priority = reply.priority
        self.owner = reply.owner
        self.timeout = reply.timeout
        self.engaged = reply.engaged
        self.released = reply.released

    def __repr__(self) -> str:
        return f"RemoteLock({self.id}, priority={self.priority}, owner={self.owner!r})"

    async def renew(self) -> None:
        """The heartbeat: released for the next ``timeout`` seconds
        (:class:`RemoteLockError` for a plain lock, or one released)."""
        self._note(await self.remote._request(RenewLock(client=self.owner, lock=self.id)))

    async def release(self) -> None:
        """Remove the lock for good (once released, nothing more is sent)."""
        if not self.released:
            self._note(await self.remote._request(Unlock(client=self.owner, lock=self.id)))

    def _note(self, reply: Reply) -> None:
        lock = cast(LockReply, _expect(reply, LockReply))
        self.engaged, self.released = lock.engaged, lock.released

    async def __aenter__(self) -> RemoteLock:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.release()


class RemoteExit:
    """A remote server's emergency exit (from :meth:`RemoteServer.emergency_exit`)."""

    def __init__(self, remote: RemoteServer, name: str) -> None:
        self.remote = remote
        self.name = name
        self.triggered = False
        self.count = 0
        self.reason = ""

    async def trigger(self, reason: str = "") -> None:
        """Stop the robot now (the server stops it before it answers); raises
        :class:`RemoteRefused` if the robot did not take the stop."""
        reply = await self.remote._request(Trigger(exit=self.name, reason=reason))
        self._note(cast(ExitReply, _expect(reply, ExitReply)))

    async def release(self) -> None:
        reply = await self.remote._request(Release(exit=self.name))
        self._note(cast(ExitReply, _expect(reply, ExitReply)))

    def _note(self, reply: ExitReply) -> None:
        self.triggered, self.count, self.reason = reply.triggered, reply.count, reply.reason
        if not reply.stopped:
            raise RemoteRefused(f"emergency exit {self.name!r}: the robot did not take the stop")


class RemoteServer:
    """A server reached over Zenoh.  ``async with RemoteServer(prefix) as remote:``

    ``settings`` default to peer mode connecting to ``tcp/127.0.0.1:7447``, no
    multicast, a 1 s lease.  ``timeout``: seconds a request waits for its reply
    (a submission: for its verdict); ``retries``: how many times an unanswered
    request is sent again.  Entering fails with :class:`~.session.RemoteError` if
    no server answers under ``prefix``.
    """

    def __init__(
        self,
        prefix: str = "commanding_sensors/sim",
        *,
        settings: ZenohSettings | None = None,
        timeout: float = 5.0,
        retries: int = 1,
        history_size: int = 1000,
        subscriber_queue: int = 10_000,
    ) -> None:
        self.keys = Keys(prefix)
        self.settings = settings or ZenohSettings(connect=(DEFAULT_ENDPOINT,))
        self.timeout = timeout
        self.retries = retries
        self.subscriber_queue = subscriber_queue
        self._history: deque[Decision] = deque(maxlen=history_size)
        self._undecoded: deque[bytes] = deque(maxlen=history_size)
        """Decisions as they came, decoded when ``history`` is next read (appended
        on Zenoh's thread: see :meth:`_on_record`)."""
        self._status: wire.Status | None = None
        self._clients: dict[str, RemoteClient] = {}  # connected
        self._answering: dict[str, RemoteClient] = {}  # connected, or awaiting verdicts
        self._exits: dict[str, RemoteExit] = {}
        self._subscriptions: dict[RemoteSubscription, None] = {}
        self._entities: list[object] = []
        self._session: zenoh.Session | None = None
        self.server_present = False
        """Whether the server's liveliness token is seen (it goes when the server
        process ends or is cut off)."""

    # ------------------------------------------------------------------ lifecycle

    async def __aenter__(self) -> RemoteServer:
        self._loop = loop = asyncio.get_running_loop()
        session = self._session = await open_session(self.settings)
        keys = self.keys
        try:
            self._reacted_out = session.declare_publisher(
                keys.reacted, congestion_control=zenoh.CongestionControl.DROP, express=True
            )
            self._submit_out = session.declare_publisher(
                keys.submit, congestion_control=zenoh.CongestionControl.DROP, express=True
            )
            self._entities += [self._reacted_out, self._submit_out]
            records = zenoh.handlers.Callback(self._on_record(), indirect=False)
            self._entities.append(session.declare_subscriber(keys.records, records))
            self._entities.append(
                session.declare_subscriber(
                    keys.status,
                    self._in_thread(lambda b: decode(wire.Status, b, "status"), self._note_status),
                )
            )
            presence = to_loop(loop, self._server_presence)

            def server_token(sample: zenoh.Sample) -> None:
                presence(sample.kind is zenoh.SampleKind.PUT)

            self._entities.append(
                session.liveliness().declare_subscriber(
                    keys.server, zenoh.handlers.Callback(server_token, indirect=False), history=True
                )
            )
            snapshot = await self._request(Snapshot())
        except BaseException:
            undeclare(*reversed(self._entities))
            await close_session(session)
            raise
        self.server_present = True  # it answered (its token may still be on its way)
        if isinstance(snapshot, SnapshotReply):
            self._undecoded.clear()  # (the snapshot has them)
            self._history.extend(snapshot.history)
            self._note_status(snapshot.status)
        return self

    async def __aexit__(self, *exc: object) -> None:
        for client in list(self._clients.values()):
            client.disconnect()
        for client in list(self._answering.values()):
            for submission in list(client._pending.values()):
                submission.future.cancel()
            client._close()
        for subscription in list(self._subscriptions):
            subscription.close()
        undeclare(*reversed(self._entities))
        self._entities.clear()
        if self._session is not None:
            await close_session(self._session)
            self._session = None

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise RemoteError("the remote server is not entered")
        return self._session

    def _in_thread(
        self, parse: Callable[[bytes], T], deliver: Callable[[T], object]
    ) -> zenoh.handlers.Callback[zenoh.Sample]:
        """A subscriber's callback: parse on Zenoh's thread, deliver on the loop."""
        queued = to_loop(self._loop, deliver)

        def received(sample: zenoh.Sample) -> None:
            try:
                queued(parse(sample.payload.to_bytes()))
            except WireError as error:
                logger.debug("%s", error)

        return zenoh.handlers.Callback(received, indirect=False)

    # ------------------------------------------------------------------ requests

    def _send(self, message: BaseModel, then: Callable[[Returned], object]) -> None:
        """Send a request; ``then(answer)`` on the loop: the reply, an exception (a
        payload that is not a reply), or ``None`` if no reply came within
        ``timeout`` (Zenoh reports that as an error reply; the bridge sends none)."""
        answered = to_loop(self._loop, then)
        replied = False

        def on_reply(reply: zenoh.Reply) -> None:
            nonlocal replied
            ok = reply.ok
            if ok is None:
                err = reply.err
                logger.debug("%s: %s", self.keys.rpc, err.payload.to_string() if err else "?")
                return  # a timeout: no answer (on_done says so)
            replied = True
            try:
                answered(decode_reply(ok.payload.to_bytes()))
            except WireError as error:
                answered(error)

        def on_done() -> None:
            if not replied:
                answered(None)

        try:
            self.session.get(
                self.keys.rpc,
                zenoh.handlers.Callback(on_reply, on_done, indirect=False),
                payload=encode(message),
                timeout=self.timeout,
                congestion_control=zenoh.CongestionControl.DROP,
                express=True,
            )
        except zenoh.ZError as error:
            answered(RemoteError(f"the request could not be sent: {error}"))

    async def _request(self, message: BaseModel) -> Reply:
        """Send ``message`` and await its reply (sent again ``retries`` times)."""
        for _ in range(self.retries + 1):
            future: asyncio.Future[Returned] = self._loop.create_future()
            self._send(message, functools.partial(_settle, future))
            reply = await future
            if isinstance(reply, Exception):
                raise reply
            if reply is not None:
                return reply
        raise RemoteError(
            f"no server answered {self.keys.rpc} within {self.timeout:g} s "
            f"({self.retries + 1} attempts)"
        )

    def _publish_submit(self, payload: bytes) -> None:
        try:
            self._submit_out.put(payload)
        except zenoh.ZError as error:  # its timer sends it again, or gives up
            logger.debug("a submission was not sent: %s", error)

    def _publish_reacted(self, reacted: Reacted) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._reacted_out.put(encode(reacted))

    # ------------------------------------------------------------------ what arrives

    def _on_record(self) -> Callable[[zenoh.Sample], None]:
        """The records subscriber's callback (on a Zenoh thread).  A message holds
        the records of one turn of the server's loop, one per line.

        Every command brings two records (its verdict, its decision).  With no
        subscription here, nobody reads the verdicts, and the decisions are only
        kept for ``history``: the callback then drops the one and files the other
        undecoded, with no pydantic and no hop into the loop, so that it holds
        the GIL for a moment only.  Anything else (notices, or every record for a
        subscription) is decoded here and handled on the loop."""
        queued = to_loop(self._loop, self._records_arrived)
        subscriptions, undecoded = self._subscriptions, self._undecoded

        def received(sample: zenoh.Sample) -> None:
            records: list[ServerRecord] = []
            for line in sample.payload.to_bytes().split(b"\n"):
                if not subscriptions:
                    if line.startswith(b'{"kind":"verdict"'):
                        continue
                    if line.startswith(b'{"kind":"decision"'):
                        undecoded.append(line)
                        continue
                try:
                    records.append(decode_record(line))
                except WireError as error:
                    logger.debug("%s", error)
            if records:
                queued(records)

        return received

    def _decode_history(self) -> None:
        """Decode the decisions filed undecoded, in order, into ``_history``."""
        while self._undecoded:
            payload = self._undecoded.popleft()
            try:
                decision = decode_record(payload)
            except WireError as error:
                logger.debug("%s", error)
                continue
            if isinstance(decision, Decision):
                self._history.append(decision)

    def _records_arrived(self, records: list[ServerRecord]) -> None:
        for record in records:
            self._record(record)

    def _record(self, record: ServerRecord) -> None:
        if isinstance(record, Decision):
            self._decode_history()  # those filed before it come first
            self._history.append(record)
        elif isinstance(record, Notice) and record.event == "disconnect" and record.client:
            client = self._clients.get(record.client)
            if client is not None:
                client.disconnect()
        for subscription in self._subscriptions:
            subscription.push(record)

    def _note_status(self, status: wire.Status) -> None:
        self._status = status
        for info in status.clients:
            client = self._clients.get(info.name)
            if client is not None:
                client._priority = info.priority
                client.holding = info.holding
                client.accepted, client.rejected = info.accepted, info.rejected

    def _server_presence(self, there: bool) -> None:
        self.server_present = there
        if not there and self._clients:
            logger.warning("the server's presence ended; its remote clients are disconnected")
            for client in list(self._clients.values()):
                client.disconnect()

    # ------------------------------------------------------------------ the interface

    async def connect(
        self,
        name: str,
        priority: int = 5,
        *,
        reactor: bool = False,
        hold: float | None = None,
        max_speed: float | None = None,
        max_turn_rate: float | None = None,
        clamp: bool = False,
    ) -> RemoteClient:
        """Connect a client under a unique ``name``: declare its liveliness token,
        then ask the server.  ``hold``, ``max_speed``, ``max_turn_rate`` and
        ``clamp`` are its stream settings, as ``Server.connect`` takes them
        (``hold`` ``None``: the server's default).  A bad value raises
        :class:`~.wire.WireError` here, naming the field and the value, before
        anything is sent; :class:`RemoteRefused` says why the server would not
        (a name taken, a bad value, no presence seen)."""
        try:
            request = Connect(
                client=name,
                priority=priority,
                reactor=reactor,
                hold=hold,
                max_speed=max_speed,
                max_turn_rate=max_turn_rate,
                clamp=clamp,
            )
        except ValidationError as error:
            raise WireError(explain("connect", error, whole_path=True)) from None
        if request.client in self._answering:
            raise RemoteRefused(f"connect: a client named {name!r} is already connected from here")
        # Where its answers come, then its presence, then the request.
        answers = self.session.declare_subscriber(
            self.keys.answers(request.client),
            self._in_thread(
                lambda b: decode(Answer, b, "answer"),
                functools.partial(self._answered, request.client),
            ),
        )
        token = self.session.liveliness().declare_token(self.keys.client(request.client))
        try:
            reply = await self._request(request)
            connected = cast(Connected, _expect(reply, Connected))
        except BaseException:
            undeclare(token, answers)
            raise
        client = RemoteClient(self, connected, token, answers)
        self._clients[client.name] = client
        self._answering[client.name] = client
        return client

    def _answered(self, name: str, answer: Answer) -> None:
        client = self._answering.get(name)
        if client is not None:
            client._answer(answer)

    async def set_priority(self, name: str, priority: int) -> None:
        """Change a client's default priority at the server."""
        reply = await self._request(SetPriority(client=name, priority=priority))
        _expect(reply, Done)
        client = self._clients.get(name)
        if client is not None:
            client._priority = priority

    async def disconnect(self, name: str) -> None:
        """Ask the server to disconnect ``name`` (one of this process's clients)."""
        client = self._clients.get(name)
        reply = await self._request(Disconnect(client=name))
        _expect(reply, Done)
        if client is not None:
            client.disconnect()

    async def lock(
        self,
        priority: int,
        owner: str,
        *,
        timeout: float | None = None,  # noqa: ASYNC109 (the lock's heartbeat, not the call's)
    ) -> RemoteLock:
        """Engage a lock at ``priority``: every command of lower priority is refused
        until it is released (with a ``timeout``: a heartbeat lock, engaged now and
        whenever not renewed within ``timeout`` s).  ``owner`` is one of this
        process's connected clients: the server checks it as it checks a
        submission.  When the owner leaves, a plain lock is released with it; a
        heartbeat lock stays and engages (nobody renews it), and the owner's name
        connecting again gets it back by asking for the same priority and timeout."""
        try:
            request = LockRequest(client=owner, priority=priority, timeout=timeout)
        except ValidationError as error:
            raise WireError(explain("lock", error, whole_path=True)) from None
        return RemoteLock(self, cast(LockReply, _expect(await self._request(request), LockReply)))

    def emergency_exit(self, name: str) -> RemoteExit:
        """The remote server's emergency exit called ``name``."""
        if name not in self._exits:
            self._exits[name] = RemoteExit(self, name)
        return self._exits[name]

    def unsubscribe(self, subscription: Subscription) -> None:
        """Stop sending to ``subscription`` (what :meth:`Subscription.close` calls)."""
        self._subscriptions.pop(subscription, None)

    def subscribe(self) -> RemoteSubscription:
        """Every verdict, decision and notice the server publishes from now on."""
        subscription = RemoteSubscription(self, self.subscriber_queue)
        self._subscriptions[subscription] = None
        return subscription

    async def snapshot(self) -> SnapshotReply:
        """The server's status and history now (also kept as ``status``, ``history``)."""
        reply = cast(SnapshotReply, _expect(await self._request(Snapshot()), SnapshotReply))
        self._undecoded.clear()
        self._history.clear()
        self._history.extend(reply.history)
        self._note_status(reply.status)
        return reply

    @property
    def status(self) -> wire.Status | None:
        """The last status the server published."""
        return self._status

    @property
    def state(self) -> RobotState | None:
        return self._status.state if self._status is not None else None

    @property
    def control(self) -> Control | None:
        return self._status.control if self._status is not None else None

    @property
    def history(self) -> tuple[Decision, ...]:
        self._decode_history()
        return tuple(self._history)

    @property
    def clients(self) -> tuple[RemoteClient, ...]:
        """This process's clients that are connected."""
        return tuple(self._clients.values())


# ---------------------------------------------------------------------- the hub


class RemoteAttached:
    """A reactor running on a remote server's frames (from :meth:`RemoteHub.attach`)."""

    def __init__(self, hub: RemoteHub, reactor: Reactor, client: RemoteClient) -> None:
        self._hub = hub
        self.reactor = reactor
        self.client = client
        self.detached = False

    @property
    def status(self) -> Status:
        return status_of(self.reactor)

    def detach(self) -> None:
        """Stop reacting and leave the server (``on_detach`` is called once)."""
        if self.detached:
            return
        self.detached = True
        self.client.disconnect()
        self._hub._attached.pop(self, None)
        try:
            notify_detached(self.reactor)
        except Exception:
            logger.exception("%s: on_detach raised; it is detached all the same", self.reactor.name)


def _retrieved(future: asyncio.Future[Verdict]) -> None:
    """A reactor does not wait for its verdicts: a failed one is only logged."""
    if not future.cancelled() and future.exception() is not None:
        logger.debug("a reactor's submission failed: %s", future.exception())


class RemoteHub:
    """The sensing task's counterpart in a remote process: it receives the frames
    the server publishes and runs reactors on them as
    :class:`~commanding_sensors.sensing.SensorHub` does, each as its own remote
    client.  A reactor that falls behind gets the newest frame (``skipped``
    counts the others), as locally."""

    def __init__(self, remote: RemoteServer) -> None:
        self.remote = remote
        self._attached: dict[RemoteAttached, None] = {}
        self._latest: Frame | None = None
        self._new = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self._subscriber: object = None
        self.frames = 0
        self.skipped = 0

    async def __aenter__(self) -> RemoteHub:
        loop = asyncio.get_running_loop()
        deliver = to_loop(loop, self._deliver)

        def received(sample: zenoh.Sample) -> None:
            try:
                deliver(decode(FrameMessage, sample.payload.to_bytes(), "frame").frame())
            except WireError as error:
                logger.debug("%s", error)

        self._subscriber = self.remote.session.declare_subscriber(
            self.remote.keys.frames, zenoh.handlers.Callback(received, indirect=False)
        )
        self._task = asyncio.create_task(self._react(), name="remote-hub")
        return self

    async def __aexit__(self, *exc: object) -> None:
        undeclare(self._subscriber)
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        for attached in list(self._attached):
            attached.detach()

    @property
    def attached(self) -> tuple[RemoteAttached, ...]:
        return tuple(self._attached)

    async def attach(
        self, reactor: Reactor, *, name: str | None = None, priority: int | None = None
    ) -> RemoteAttached:
        """Run ``reactor`` as a remote client: ``on_attach`` now, then
        ``react(frame)`` on every frame, its command submitted for that frame."""
        notify_attached(reactor)
        try:
            client = await self.remote.connect(
                name or reactor.name,
                reactor.priority if priority is None else priority,
                reactor=True,
            )
        except BaseException:
            notify_detached(reactor)
            raise
        attached = RemoteAttached(self, reactor, client)
        self._attached[attached] = None
        return attached

    def _deliver(self, frame: Frame) -> None:
        if self._new.is_set():
            self.skipped += 1
        self._latest = frame
        self._new.set()

    async def _react(self) -> None:
        while True:
            await self._new.wait()
            self._new.clear()
            frame = self._latest
            assert frame is not None
            self.frames += 1
            for attached in list(self._attached):
                client = attached.client
                if not client.connected:
                    attached.detach()
                    continue
                try:
                    command = attached.reactor.react(frame)
                except Exception:
                    logger.exception("%s crashed; detaching it", attached.reactor.name)
                    attached.detach()
                    continue
                if command is None:
                    client.reacted(frame.seq)
                else:
                    try:
                        client.submit_nowait(command, frame=frame.seq).add_done_callback(_retrieved)
                    except (CommandingSensorsError, ValueError) as error:
                        logger.warning("%s: %s", attached.reactor.name, error)
                        client.reacted(frame.seq)
