"""The driver: a :class:`~commanding_sensors.Robot` over a serial port.

``async with SerialRobot("/dev/ttyUSB0") as robot:`` opens the port (any pyserial
URL: a device, ``socket://host:port``, ``loop://``, ``rfc2217://``...), says
``HELLO`` and returns once the robot has answered; leaving the block stops the
robot (if the link is up), ends the driver's task and closes the port.

It is a thin asyncio shell around a :class:`~.codec.Codec`: received bytes go
through the codec on the event loop's callback, and each reply completes the
request with the same sequence number.  One owned task (the *link keeper*) opens
the port, says ``HELLO``, sends ``PING`` when idle, and after a link loss reopens
and re-handshakes with exponential backoff.  See ``docs/protocol.md`` for the
timeouts, retries and what a link loss means for a command.

While the link is not up the robot is *treated as stopped*: ``read_state`` answers
at once with the last known pose, ``motion=stopped`` and zero speeds, stamped now,
which is what the robot is doing, or soon will be (its watchdog stops it when no
frame has come for a while, and the ``HELLO`` that brings the link back stops it
too); every other call but ``stop`` raises :class:`RobotError`, so a command is
never reported executed that was not acknowledged.  Each outage is logged once.

Reading times are this loop's clock at the moment the reply arrived minus the age
the robot sent (the wire's own transit time is not subtracted).
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import os
import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Self, TypeVar

from ..commands import Command
from ..lifetime import LinkKeeper
from ..robot import (
    BumperState,
    InfraredScan,
    LinkState,
    Motion,
    Pose,
    RobotError,
    RobotLimits,
    RobotState,
    SonarScan,
)
from .codec import Codec, Malformed
from .framing import MAX_PAYLOAD, OVERHEAD, SEQ_MODULO
from .link import Link, try_open_link
from .messages import (
    LABMATE,
    VERSION,
    Ack,
    Bumpers,
    Error,
    ErrorCode,
    Execute,
    Hello,
    Infrared,
    LabmateMessages,
    MessageSet,
    Ping,
    Read,
    Reading,
    Reply,
    Request,
    Sonars,
    Status,
    Welcome,
    fit_to_wire,
)
from .session import Numbering

log = logging.getLogger(__name__)

BITS_PER_BYTE = 10
"""8N1: a start bit, 8 data bits, a stop bit."""
LONGEST_FRAME = MAX_PAYLOAD + OVERHEAD


@dataclass
class LinkStats:
    """Counted since the driver was made."""

    frames_sent: int = 0
    """Frames written, retries included."""
    frames_received: int = 0
    """Intact frames received."""
    checksum_errors: int = 0
    header_errors: int = 0
    oversized: int = 0
    malformed: int = 0
    """Intact frames whose payload the message set refused."""
    stale: int = 0
    """Replies to no pending request (a late copy, after its request was answered)."""
    echoes: int = 0
    """Frames carrying a request, not a reply (a line that echoes what is written,
    as ``loop://`` does): ignored, so the request they copy times out."""
    timeouts: int = 0
    """Attempts that got no reply in time."""
    retries: int = 0
    failures: int = 0
    """Requests given up on after every attempt."""
    reconnects: int = 0
    """Times the link came back up after being down."""
    link_losses: int = 0


_R = TypeVar("_R", bound=Reply)
_Pending = asyncio.Future[tuple[Reply, float]]


class SerialRobot(LinkKeeper):
    """Implements :class:`~commanding_sensors.Robot` over the serial protocol.

    ``url``: a pyserial URL or device path (``/dev/ttyUSB0``, ``socket://host:port``,
    ``loop://``, which echoes every request and so never finds a robot).
    ``timeout``: seconds the robot has to answer one attempt, on top of the frames'
    wire time at ``baudrate``.  ``retries``: further attempts before giving up.
    ``keepalive``: seconds of idleness before a ``PING`` (``None``: never; the
    robot's watchdog then stops a robot left moving).  ``backoff``: first and
    longest wait between reconnection attempts.  ``connect_timeout``: how long
    entering the ``async with`` waits for the first ``HELLO`` to be answered.
    ``on_link`` is called with each new :class:`LinkState`.

    While the link is not up (connecting or down), :meth:`read_state` reports the
    robot stopped at its last known pose (the robot's watchdog and the reconnecting
    ``HELLO`` stop the real one), :meth:`stop` returns, and every other call raises
    :class:`RobotError` at once.
    """

    def __init__(
        self,
        url: str,
        baudrate: int = 9600,
        *,
        timeout: float = 0.3,
        retries: int = 2,
        keepalive: float | None = 0.5,
        backoff: tuple[float, float] = (0.1, 5.0),
        connect_timeout: float = 5.0,
        on_link: Callable[[LinkState], None] | None = None,
        messages: MessageSet = LABMATE,
        limits: RobotLimits | None = None,
        **serial_options: Any,
    ) -> None:
        self.url = url
        self.label = f"serial {url}"
        limits = limits if limits is not None else RobotLimits()
        self.limits = fit_to_wire(limits) if isinstance(messages, LabmateMessages) else limits
        """What the robot at the other end can do (the server checks commands
        against these at ``submit``); the LABMATE's by default, never beyond what
        the wire encoding carries (:func:`~.messages.fit_to_wire`)."""
        self.baudrate = baudrate
        self.timeout = timeout
        self.retries = retries
        self.keepalive = keepalive
        self.backoff = backoff
        self.connect_timeout = connect_timeout
        self.on_link = on_link
        self.serial_options = serial_options
        self.codec = Codec(messages)
        self.welcome: Welcome | None = None
        """The robot's answer to the last ``HELLO``."""
        self.link = LinkState.CLOSED
        self._stats = LinkStats()
        self.session = random.randrange(2**32)
        """This driver's session id, sent in every ``HELLO``: the robot recognises a
        retry across a reconnection by it (``docs/protocol.md``, "Exactly once")."""
        self._numbers = Numbering(random.randrange(SEQ_MODULO))
        self._room = asyncio.Event()
        """Set when a request leaves the window of requests in flight."""
        self._pending: dict[int, _Pending] = {}
        self._port: Link | None = None
        self._changed = asyncio.Event()
        self._last_sent = 0.0
        self._keeper: asyncio.Task[None] | None = None
        self._why = "not opened yet"
        self._outage = False
        """The link has gone down since it was last up: logged once, quieter after."""
        self._told: set[str] = set()
        """Warnings given once in this outage."""
        self._pose: tuple[float, Pose] | None = None
        """The newest pose the robot reported, and its time."""

    # ---- the link ---------------------------------------------------------------

    @property
    def stats(self) -> LinkStats:
        s = self.codec.stats
        self._stats.checksum_errors = s.checksum_errors
        self._stats.header_errors = s.header_errors
        self._stats.oversized = s.oversized
        self._stats.malformed = self.codec.malformed
        return self._stats

    def attempt_timeout(self, request_bytes: int = OVERHEAD) -> float:
        """Seconds one attempt waits: ``timeout`` plus the wire time of the request
        and of the longest reply at ``baudrate``."""
        return self.timeout + (request_bytes + LONGEST_FRAME) * BITS_PER_BYTE / self.baudrate

    def _set_link(self, state: LinkState, why: str = "") -> None:
        if state is self.link:
            return
        if state is LinkState.DOWN and self.link is LinkState.UP:
            self._stats.link_losses += 1
        self.link = state
        self._why = why
        if state is LinkState.UP or state is LinkState.CLOSED:
            level = logging.INFO
        elif self._outage:
            level = logging.DEBUG  # the same outage, another failed attempt
        else:
            level = logging.WARNING if state is LinkState.DOWN else logging.INFO
        if state is LinkState.DOWN:
            self._outage = True
        elif state is LinkState.UP:
            self._outage = False
            self._told.clear()
        log.log(
            level,
            "serial %s: link %s%s",
            self.url,
            state,
            f" ({why})" if why else "",
        )
        self._changed.set()
        self._changed = asyncio.Event()
        if self.on_link is not None:
            self.on_link(state)

    def _link_down(self, why: str) -> None:
        """The link is down: every request in flight fails now (it is not sent
        again: the ``HELLO`` that brings the link back stops the robot, after any
        copy of it already on the wire)."""
        self._fail_pending(why)
        if self.link in (LinkState.UP, LinkState.CONNECTING):
            self._set_link(LinkState.DOWN, why)

    def _on_data(self, data: bytes) -> None:
        now = asyncio.get_running_loop().time()
        for received in self.codec.feed(data):
            self._stats.frames_received += 1
            future = self._pending.get(received.seq)
            if isinstance(received.message, Malformed):
                continue  # counted by the codec; the attempt times out and retries
            if isinstance(received.message, Request):
                self._stats.echoes += 1
                continue
            if future is None or future.done():
                self._stats.stale += 1
                continue
            future.set_result((received.message, now))

    def _on_lost(self, exc: Exception | None) -> None:
        self._port = None
        why = f"port lost: {exc}" if exc else "port closed"
        self._fail_pending(why)
        self._link_down(why)

    def _fail_pending(self, why: str) -> None:
        for future in self._pending.values():
            if not future.done():
                future.set_exception(RobotError(f"link lost before a reply ({why})"))

    async def _keep_link(self) -> None:
        """The link keeper: (re)open, handshake, keep alive; back off after failures."""
        wait = self.backoff[0]
        first = True
        while True:
            self._set_link(LinkState.CONNECTING, "opening" if self._port is None else "hello")
            if await self._connect():
                if not first:
                    self._stats.reconnects += 1
                first = False
                wait = self.backoff[0]
                self._set_link(LinkState.UP)
                await self._while_up()
            await asyncio.sleep(wait)
            wait = min(wait * 2, self.backoff[1])

    async def _connect(self) -> bool:
        if self._port is None:
            self._port = await try_open_link(
                self.url,
                self._on_data,
                self._on_lost,
                on_failure=functools.partial(self._set_link, LinkState.DOWN),
                baudrate=self.baudrate,
                **self.serial_options,
            )
            if self._port is None:
                return False
        try:
            self.welcome, _ = await self._exchange(Hello(VERSION, self.session), Welcome)
        except RobotError as exc:
            self._link_down(f"no answer to HELLO: {exc}")
            return False
        return True

    async def _while_up(self) -> None:
        loop = asyncio.get_running_loop()
        while self.link is LinkState.UP:
            changed = self._changed
            if self.keepalive is None:
                await changed.wait()
                continue
            idle = loop.time() - self._last_sent
            if idle < self.keepalive:
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(self.keepalive - idle):
                        await changed.wait()
                continue
            with contextlib.suppress(RobotError):
                await self._request(Ping(), Ack)

    # ---- requests ---------------------------------------------------------------

    async def _request(self, message: Request, expect: type[_R]) -> tuple[_R, float]:
        """Send ``message`` while the link is up; its reply and when it arrived."""
        if self.link is not LinkState.UP:
            raise RobotError(f"serial link {self.link} ({self._why}): {_name(message)} not sent")
        return await self._exchange(message, expect)

    async def _exchange(self, message: Request, expect: type[_R]) -> tuple[_R, float]:
        port = self._port
        if port is None:
            raise RobotError(f"serial port not open: {_name(message)} not sent")
        seq = await self._number(message)
        try:
            frame = self.codec.encode(seq, message)
        except ValueError as exc:  # a value the wire cannot carry: never sent
            self._release(seq)
            raise RobotError(f"{_name(message)} cannot be sent: {exc}") from None
        future: _Pending = asyncio.get_running_loop().create_future()
        self._pending[seq] = future
        wait = self.attempt_timeout(len(frame))
        try:
            for attempt in range(1 + self.retries):
                if attempt:
                    self._stats.retries += 1
                if self._port is not port:
                    raise RobotError(f"serial port lost: {_name(message)} not acknowledged")
                port.write(frame)
                self._stats.frames_sent += 1
                self._last_sent = asyncio.get_running_loop().time()
                done, _ = await asyncio.wait({future}, timeout=wait)
                if done:
                    break
                self._stats.timeouts += 1
            else:
                self._stats.failures += 1
                del self._pending[seq]
                self._link_down(f"no reply to {_name(message)}")
                raise RobotError(
                    f"{_name(message)} not acknowledged after {1 + self.retries} attempts"
                )
            reply, at = future.result()
        finally:
            self._pending.pop(seq, None)
            self._release(seq)
        if isinstance(reply, Error):
            if reply.code is ErrorCode.NOT_CONNECTED:
                self._link_down("the robot's controller restarted")
            raise RobotError(f"robot refused {_name(message)}: {reply.code.name} {reply.text}")
        if not isinstance(reply, expect):
            raise RobotError(f"{_name(message)} answered with {type(reply).__name__}")
        return reply, at

    async def _number(self, message: Request) -> int:
        """The next sequence number; while the oldest request in flight would fall
        behind the robot's window, wait for it to end (it ends within its attempts)."""
        seq = self._numbers.take()
        if seq is not None:
            return seq
        try:
            async with asyncio.timeout((1 + self.retries) * self.attempt_timeout(LONGEST_FRAME)):
                while (seq := self._numbers.take()) is None:
                    self._room.clear()
                    await self._room.wait()
        except TimeoutError:
            raise RobotError(f"{_name(message)} not sent: too many requests in flight") from None
        return seq

    def _release(self, seq: int) -> None:
        self._numbers.release(seq)
        self._room.set()

    # ---- Robot --------------------------------------------------------------------

    async def execute(self, command: Command) -> None:
        await self._request(Execute(command), Ack)

    async def stop(self) -> None:
        """Stop the robot.  With the link down this returns without raising: the
        robot is stopped anyway, by its watchdog during the silence and by the
        ``HELLO`` that brings the link back up.  Raises :class:`RobotError` only
        when the robot answers and refuses."""
        try:
            await self._request(Execute(Command.stop()), Ack)
        except RobotError as exc:
            if self.link is LinkState.UP:
                raise
            self._once("stop", "STOP not delivered (%s); the robot stops itself", exc)

    async def read_state(self) -> RobotState:
        """The robot's state, or, while the link is not up (or when it went down
        during this read), the robot treated as stopped: the last known pose,
        ``motion=stopped``, zero speeds, stamped now.  Raises :class:`RobotError`
        when the robot refuses, when the driver is closed, and when the link is
        down before any pose was ever known."""
        if self.link is LinkState.UP:
            try:
                s, at = await self._request(Read(Reading.STATUS), Status)
            except RobotError:
                if self.link is LinkState.UP:
                    raise
            else:
                self._note_pose(at - s.age, s.pose)
                return RobotState(
                    time=at - s.age,
                    pose=s.pose,
                    linear=s.linear,
                    angular=s.angular,
                    motion=s.motion,
                )
        return self._stopped()

    def _stopped(self) -> RobotState:
        if self.link is LinkState.CLOSED:
            raise RobotError(f"serial {self.url}: driver closed")
        if self._pose is None:
            raise RobotError(f"serial link {self.link} ({self._why}) and no pose known yet")
        self._once(
            "stopped",
            "link %s (%s): the robot is reported stopped at its last known pose until the "
            "link is back",
            self.link,
            self._why,
        )
        return RobotState(
            time=asyncio.get_running_loop().time(),
            pose=self._pose[1],
            linear=0.0,
            angular=0.0,
            motion=Motion.STOPPED,
        )

    def _note_pose(self, time: float, pose: Pose) -> None:
        if self._pose is None or time >= self._pose[0]:
            self._pose = (time, pose)

    def _once(self, key: str, message: str, *args: object) -> None:
        """Warn once per outage (at debug level after that)."""
        level = logging.DEBUG if key in self._told else logging.WARNING
        self._told.add(key)
        log.log(level, "serial %s: " + message, self.url, *args)

    async def read_sonars(self) -> SonarScan:
        s, at = await self._request(Read(Reading.SONARS), Sonars)
        times = tuple(at - age for age in s.ages)
        self._note_pose(at - s.age, s.pose)
        return SonarScan(time=at - s.age, ranges=s.ranges, times=times, pose=s.pose)

    async def read_infrared(self) -> InfraredScan:
        s, at = await self._request(Read(Reading.INFRARED), Infrared)
        return InfraredScan(time=at - s.age, ranges=s.ranges)

    async def read_bumpers(self) -> BumperState:
        s, at = await self._request(Read(Reading.BUMPERS), Bumpers)
        return BumperState(time=at - s.age, pressed=s.pressed)

    # ---- lifetime -----------------------------------------------------------------

    async def __aenter__(self) -> Self:
        device = "://" not in self.url and self.url.startswith(("/", "."))
        if device and not await asyncio.to_thread(os.path.exists, self.url):
            # a device path that is not there fails at once, not after connect_timeout
            raise RobotError(f"serial {self.url}: no such port")
        return await super().__aenter__()

    async def _close_link(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            port.close()
        self._fail_pending("driver closed")
        self._set_link(LinkState.CLOSED, "closed")


def _name(message: Request) -> str:
    match message:
        case Execute(command):
            return str(command.name)
        case Read(what):
            return f"READ-{what.upper()}"
    return type(message).__name__.upper()
