"""The robot's side of the serial protocol: any :class:`~commanding_sensors.Robot`
served behind it, on a new pseudo-terminal or on a given port.

:class:`Emulator` is the controller's logic (sessions, at-most-once commands,
``STOP`` overtaking, the watchdog); :func:`serve` puts it on a link and owns its
tasks.  It serves whatever robot it is given; the command line that wires a
simulated world behind it, ``python -m commanding_sensors.emulator``, is in
:mod:`commanding_sensors.tooling.emulator`, with the other entry points.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass

from ..body import BUMPER_COUNT
from ..commands import Command, CommandName
from ..description import RobotDescription
from ..robot import INFRARED_COUNT, SONAR_COUNT, Robot, RobotError
from .codec import Codec, Malformed
from .framing import worth_logging
from .link import PseudoTerminal, serve_link
from .messages import (
    VERSION,
    Ack,
    Bumpers,
    Error,
    ErrorCode,
    Execute,
    Hello,
    Infrared,
    Message,
    Ping,
    Read,
    Reading,
    Reply,
    Sonars,
    Status,
    Welcome,
)
from .session import Arrival, Deduplicator, Ticket

log = logging.getLogger(__name__)


OnSession = Callable[[], Awaitable[None]]


@dataclass
class EmulatorStats:
    requests: int = 0
    executed: int = 0
    """Commands carried out (each at most once per sequence number)."""
    duplicates: int = 0
    """Commands that came again and were answered from memory (or ignored while
    in progress), not executed."""
    too_old: int = 0
    """Requests numbered behind the window, refused ``ERROR TOO_OLD``, not executed."""
    errors: int = 0
    """``ERROR`` replies sent."""
    watchdog_stops: int = 0
    sessions: int = 0
    """``HELLO`` requests answered (a driver coming back after an outage says it again)."""
    new_sessions: int = 0
    """``HELLO`` requests that started a new session (another session id than the
    last: a new driver, not one coming back)."""


_Job = tuple[int, Message, bool, Ticket | None, int]
"""A request to carry out: its sequence number, message, whether it opens a new
session (a ``HELLO``), for a command its ticket for the session's memory, and the
session generation it came in (:attr:`~.session.Deduplicator.generation`)."""


class Emulator:
    """Serves ``robot`` behind the protocol of ``docs/protocol.md``.

    ``watchdog``: seconds of silence after which an open session's robot is
    stopped (``None``: never).  Call :meth:`feed` with received bytes; replies go to
    the ``write`` callable given to :meth:`run`, which carries out the requests
    until it is cancelled.

    ``on_session``: awaited on the ``HELLO`` of each new session, after the robot
    has stopped and before ``WELCOME`` (an error in it is the ``HELLO``'s
    ``ERROR ROBOT_ERROR``); e.g. :func:`back_to_start` for a simulator.  A
    ``HELLO`` with the last session's id (its driver coming back after an outage)
    is not a new one: the robot stays where it is, and the commands it remembers
    are still recognised (:class:`~.session.Deduplicator`).

    ``world``: the name and digest of the world the robot is in, announced in
    every ``WELCOME`` so that a driver can refuse to run against the wrong one.

    ``description``: the robot's; ``WELCOME`` announces its numbers of sonars,
    infrared sensors and bumpers (``None``: the LABMATE's, 24, 8 and 8).
    """

    def __init__(
        self,
        robot: Robot,
        *,
        watchdog: float | None = 2.0,
        codec: Codec | None = None,
        on_session: OnSession | None = None,
        world: tuple[str, bytes] | None = None,
        description: RobotDescription | None = None,
    ) -> None:
        self.robot = robot
        self.world = world
        self.on_session = on_session
        self.watchdog = watchdog
        d = description
        self.sensors = (
            (len(d.sonars), len(d.infrared), len(d.bumpers))
            if d is not None
            else (SONAR_COUNT, INFRARED_COUNT, BUMPER_COUNT)
        )
        """The numbers of sonars, infrared sensors and bumpers ``WELCOME`` announces."""
        self.codec = codec or Codec()
        self.stats = EmulatorStats()
        self.connected = False
        self.sessions = Deduplicator()
        """Which session is open and which commands it has seen."""
        self._queue: asyncio.Queue[_Job] = asyncio.Queue()
        self._write: Callable[[bytes], None] | None = None
        self._stops: set[asyncio.Task[None]] = set()
        self._heard = 0.0
        self._tripped = False

    # ---- receiving (synchronous: decides at once what each frame becomes) --------

    def feed(self, data: bytes) -> None:
        for received in self.codec.feed(data):
            self._heard = asyncio.get_running_loop().time()
            self._tripped = False
            self._dispatch(received.seq, received.message)

    def _dispatch(self, seq: int, message: Message | Malformed) -> None:
        self.stats.requests += 1
        if isinstance(message, Malformed):
            code = ErrorCode.UNKNOWN_TYPE if message.unknown_type else ErrorCode.BAD_PAYLOAD
            self._reply(seq, Error(code, message.reason))
            return
        new_session = False
        ticket: Ticket | None = None
        if isinstance(message, Hello):
            self.connected = True
            self.stats.sessions += 1
            new_session = self.sessions.hello(message.session, seq)
            if new_session:
                self.stats.new_sessions += 1
            else:
                log.info(
                    "emulator: session %#x is back; the robot stays where it is", message.session
                )
        elif not self.connected:
            self._reply(seq, Error(ErrorCode.NOT_CONNECTED, "say HELLO first"))
            return
        else:
            receipt = self.sessions.receive(seq, isinstance(message, Execute))
            if receipt.arrival is Arrival.TOO_OLD:
                self.stats.too_old += 1
                level = logging.WARNING if worth_logging(self.stats.too_old) else logging.DEBUG
                log.log(level, "emulator: seq %d is behind the window: refused", seq)
                self._reply(seq, Error(ErrorCode.TOO_OLD, "sequence number behind the window"))
                return
            ticket = receipt.ticket
            if receipt.arrival is not Arrival.NEW:
                self.stats.duplicates += 1
                if receipt.reply is not None:  # else: in progress, its reply will come
                    self._send(receipt.reply)
                return
        job = (seq, message, new_session, ticket, self.sessions.generation)
        if isinstance(message, Execute):
            if message.command.name is CommandName.STOP:
                task = asyncio.get_running_loop().create_task(self._handle(job))
                self._stops.add(task)
                task.add_done_callback(self._stops.discard)
                return
        self._queue.put_nowait(job)

    # ---- carrying out ------------------------------------------------------------

    async def run(self, write: Callable[[bytes], None]) -> None:
        """Carry out requests in order, replying through ``write``, until cancelled;
        the robot is stopped when it ends.  A sonar read runs beside the others (its
        reply comes when the ring has fired), so commands are not held up by it."""
        self._write = write
        self._heard = asyncio.get_running_loop().time()
        try:
            async with asyncio.TaskGroup() as group:
                if self.watchdog is not None:
                    group.create_task(self._watch(self.watchdog))
                while True:
                    job = await self._queue.get()
                    message = job[1]
                    if isinstance(message, Read) and message.what is Reading.SONARS:
                        # The ring fires for a few hundred milliseconds: meanwhile the
                        # controller goes on taking commands and the other reads, as a
                        # real one does (the robot itself fires one ring at a time).
                        group.create_task(self._handle(job))
                    else:
                        await self._handle(job)
        finally:
            self._write = None
            for task in list(self._stops):
                task.cancel()
            try:
                await asyncio.shield(self.robot.stop())
            except Exception:
                log.exception("emulator: the robot did not stop at the end")

    async def _handle(self, job: _Job) -> None:
        seq, message, new_session, ticket, generation = job
        try:
            reply = await self._carry_out(message, new_session)
        except RobotError as exc:
            reply = Error(ErrorCode.ROBOT_ERROR, str(exc))
        except Exception as exc:  # a bug behind the robot must not end the emulator
            log.exception("emulator: %s failed", message)
            reply = Error(ErrorCode.ROBOT_ERROR, f"{type(exc).__name__}: {exc}")
        if generation != self.sessions.generation:
            # A request of a session that has ended (a sonar read or a STOP carried out
            # beside the new HELLO): its driver is gone, and the new one must not take
            # the reply for its own request of the same number.
            log.debug("emulator: seq %d of an ended session: no reply", seq)
            return
        frame = self._reply(seq, reply)
        if ticket is not None:
            self.sessions.answered(ticket, frame)

    async def _carry_out(self, message: Message, new_session: bool = False) -> Reply:
        robot = self.robot
        now = asyncio.get_running_loop().time
        match message:
            case Hello(version):
                await robot.stop()
                if new_session and self.on_session is not None:
                    await self.on_session()
                if version != VERSION:
                    log.warning("emulator: driver speaks version %d, this is %d", version, VERSION)
                name, digest = self.world or ("", b"")
                return Welcome(VERSION, *self.sensors, name, digest)
            case Ping():
                return Ack()
            case Execute(command):
                await self._execute(command)
                return Ack()
            case Read(Reading.STATUS):
                s = await robot.read_state()
                return Status(now() - s.time, s.pose, s.linear, s.angular, s.motion)
            case Read(Reading.SONARS):
                scan = await robot.read_sonars()
                t = now()
                ages = tuple(t - fired for fired in scan.times)
                return Sonars(t - scan.time, scan.pose, scan.ranges, ages)
            case Read(Reading.INFRARED):
                ir = await robot.read_infrared()
                return Infrared(now() - ir.time, ir.ranges)
            case Read(Reading.BUMPERS):
                b = await robot.read_bumpers()
                return Bumpers(now() - b.time, b.pressed)
        return Error(ErrorCode.UNKNOWN_TYPE, f"not a request: {type(message).__name__}")

    async def _execute(self, command: Command) -> None:
        if command.name is CommandName.STOP:
            await self.robot.stop()
        else:
            await self.robot.execute(command)
        self.stats.executed += 1

    def _reply(self, seq: int, reply: Reply) -> bytes:
        if isinstance(reply, Error):
            self.stats.errors += 1
        try:
            frame = self.codec.encode(seq, reply)
        except ValueError as exc:  # the robot returned a value the wire cannot carry
            self.stats.errors += 1
            frame = self.codec.encode(seq, Error(ErrorCode.ROBOT_ERROR, str(exc)))
        self._send(frame)
        return frame

    def _send(self, frame: bytes) -> None:
        if self._write is not None:
            self._write(frame)

    async def _watch(self, silence: float) -> None:
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(silence / 4)
            if self.connected and not self._tripped and loop.time() - self._heard > silence:
                self._tripped = True
                self.stats.watchdog_stops += 1
                log.warning("emulator: no frame for %.1f s: stopping the robot", silence)
                await self.robot.stop()


@dataclass
class Served:
    """What :func:`serve` yields: the port a driver opens, and the emulator."""

    path: str
    emulator: Emulator


@contextlib.asynccontextmanager
async def serve(
    robot: Robot,
    port: str | PseudoTerminal | None = None,
    *,
    baudrate: int = 9600,
    watchdog: float | None = 2.0,
    on_session: OnSession | None = None,
    world: tuple[str, bytes] | None = None,
    description: RobotDescription | None = None,
) -> AsyncIterator[Served]:
    """Serve ``robot`` on ``port``: a pyserial URL, an existing
    :class:`PseudoTerminal` (left open on exit, so a new emulator can take over the
    same "cable"), or ``None`` for a new pseudo-terminal (closed on exit).
    ``on_session``, ``world`` and ``description``: see :class:`Emulator`.
    Leaving the block stops the robot and ends the emulator's tasks."""
    emulator = Emulator(
        robot, watchdog=watchdog, on_session=on_session, world=world, description=description
    )
    async with serve_link(port, emulator.feed, emulator.run, baudrate=baudrate) as path:
        yield Served(path, emulator)


def back_to_start(robot: Robot) -> OnSession | None:
    """A session hook for :class:`Emulator` that puts a simulated robot back where a
    freshly started simulator is: at its world's start pose, at rest, with its
    odometry zeroed (a ``RESET``).  For a robot with a ``place(x, y, heading)``
    method and a ``world.start`` pose (a :class:`~commanding_sensors.sim.SimulatedRobot`);
    ``None`` for any other (a real robot stays where it is)."""
    place = getattr(robot, "place", None)
    start = getattr(getattr(robot, "world", None), "start", None)
    if not callable(place) or start is None:
        return None

    async def start_over() -> None:
        place(*start)
        await robot.execute(Command.reset())
        log.info("emulator: new session: the robot is back at the start %s", tuple(start))

    return start_over
