"""The robot's side of the serial protocol: any :class:`~commanding_sensors.Robot`
served behind it, on a new pseudo-terminal or on a given port.

:class:`Emulator` is the controller's logic (sessions, at-most-once commands,
``STOP`` overtaking, the watchdog); :func:`serve` puts it on a link and owns its
tasks.  ``python -m commanding_sensors.emulator`` runs the simulator behind a new
pseudo-terminal and prints the port's path on the first line of its output (and,
on stderr, which world it serves).

Running an experiment over the emulator (``docs/protocol.md``, "Running an
experiment over the emulator")::

    python -m commanding_sensors.emulator --experiment experiment2   # prints PORT
    python -m examples.experiment2 --robot serial:PORT               # real time

``--experiment`` picks that experiment's world from ``examples/worlds`` (of the
checkout holding this package, else of the current directory); ``--world`` any
other.  ``--seed`` is the emulator's own: an experiment's ``--seed`` does not reach
it.  Each new session (a new driver's ``HELLO``) puts the simulated robot back at
its world's start, at rest, odometry zeroed (:func:`back_to_start`), unless
``--keep-pose``: a convenience of the simulator's; a real robot stays where it is.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import math
import signal
import sys
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path

from ..commands import Command, CommandName
from ..robot import INFRARED_COUNT, SONAR_COUNT, Robot, RobotError
from .codec import Codec, Malformed
from .framing import worth_logging
from .link import Link, PseudoTerminal, open_link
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
from .session import Deduplicator, Ticket, Verdict

log = logging.getLogger(__name__)

BUMPER_COUNT = 8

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
    """

    def __init__(
        self,
        robot: Robot,
        *,
        watchdog: float | None = 2.0,
        bumpers: int = BUMPER_COUNT,
        codec: Codec | None = None,
        on_session: OnSession | None = None,
    ) -> None:
        self.robot = robot
        self.on_session = on_session
        self.watchdog = watchdog
        self.bumpers = bumpers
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
            decision = self.sessions.receive(seq, isinstance(message, Execute))
            if decision.verdict is Verdict.TOO_OLD:
                self.stats.too_old += 1
                level = logging.WARNING if worth_logging(self.stats.too_old) else logging.DEBUG
                log.log(level, "emulator: seq %d is behind the window: refused", seq)
                self._reply(seq, Error(ErrorCode.TOO_OLD, "sequence number behind the window"))
                return
            ticket = decision.ticket
            if decision.verdict is not Verdict.NEW:
                self.stats.duplicates += 1
                if decision.reply is not None:  # else: in progress, its reply will come
                    self._send(decision.reply)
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
                return Welcome(VERSION, SONAR_COUNT, INFRARED_COUNT, self.bumpers)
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
) -> AsyncIterator[Served]:
    """Serve ``robot`` on ``port``: a pyserial URL, an existing
    :class:`PseudoTerminal` (left open on exit, so a new emulator can take over the
    same "cable"), or ``None`` for a new pseudo-terminal (closed on exit).
    ``on_session``: see :class:`Emulator`.
    Leaving the block stops the robot and ends the emulator's tasks."""
    own = port is None
    where = PseudoTerminal() if port is None else port
    emulator = Emulator(robot, watchdog=watchdog, on_session=on_session)
    lost = asyncio.Event()

    def on_lost(exc: Exception | None) -> None:
        if exc is not None:
            log.warning("emulator: port lost: %s", exc)
        lost.set()

    link: Link | None = None
    try:
        link = await open_link(where, emulator.feed, on_lost, baudrate=baudrate)
        runner = asyncio.get_running_loop().create_task(emulator.run(link.write))
        try:
            path = where.path if isinstance(where, PseudoTerminal) else where
            yield Served(path, emulator)
        finally:
            runner.cancel()
            # gather, not suppress: a cancellation of *this* task must go on.
            for outcome in await asyncio.gather(runner, return_exceptions=True):
                if isinstance(outcome, Exception):
                    log.error("a link task had failed: %r", outcome)
    finally:
        if link is not None:
            link.close()
            await asyncio.sleep(0)  # let the transports finish closing
        if own and isinstance(where, PseudoTerminal):
            where.close()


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


# ---- the command line ----------------------------------------------------------

CHECKOUT = Path(__file__).resolve().parents[2]
"""The checkout that holds the ``commanding_sensors`` package (its ``examples``)."""
WORLDS = Path("examples") / "worlds"
EXPERIMENT_WORLDS = {
    "experiment1": "hallway.toml",
    "experiment2": "wall_between.toml",
    "experiment3": "two_doors.toml",
}
"""The world file each ``examples.experimentN`` runs in."""
DEFAULT_EXPERIMENT = "experiment1"


def experiment_world(experiment: str) -> Path:
    """The world file of ``examples.<experiment>``: in the checkout that holds this
    package, else in the current directory (and if in neither, that relative path,
    for the error to name)."""
    name = EXPERIMENT_WORLDS[experiment]
    for base in (CHECKOUT, Path.cwd()):
        if (base / WORLDS / name).is_file():
            return base / WORLDS / name
    return WORLDS / name


@dataclass
class Serving:
    """What a ``--robot`` factory makes: the robot, the hook awaited on each new
    session (see :class:`Emulator`), and what is served, in words."""

    robot: Robot
    on_session: OnSession | None = None
    about: str = ""


def _simulator(args: argparse.Namespace) -> Serving:
    from ..sim import SimulatedRobot, Telemetry, World

    path = Path(args.world) if args.world else experiment_world(args.experiment)
    world = World.from_toml(path)
    # A long-lived robot: keep only the newest records (bounded memory).
    robot = SimulatedRobot(world, seed=args.seed, realtime=True, telemetry=Telemetry(limit=1000))
    on_session = None if args.keep_pose else back_to_start(robot)
    x, y, heading = world.start
    sessions = (
        "each session goes on where the last one left the robot"
        if on_session is None
        else "each new session starts there"
    )
    about = (
        f"the simulator in {path} (start x={x:g} m, y={y:g} m, heading "
        f"{math.degrees(heading):g}°; seed {args.seed}; {sessions})"
    )
    return Serving(robot, on_session, about)


def _recording(args: argparse.Namespace) -> Serving:
    from ..testing import RecordingRobot

    return Serving(RecordingRobot(keep=False), None, "a recording robot (no world)")


ROBOTS: dict[str, Callable[[argparse.Namespace], Serving]] = {
    "sim": _simulator,
    "recording": _recording,
}
"""Robot factories by ``--robot`` name; add one to serve another robot."""

EPILOG = """\
Running an experiment over the serial link:
  python -m commanding_sensors.emulator --experiment experiment2   # prints PORT
  python -m examples.experiment2 --robot serial:PORT               # in real time
"""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m commanding_sensors.emulator",
        description=(
            "Serve a robot behind the serial protocol; print the port's path "
            "(the first line of the output) and, on stderr, what is served."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--port", help="serve on this pyserial URL (default: a new pty)")
    parser.add_argument("--baudrate", type=int, default=9600)
    parser.add_argument("--robot", choices=sorted(ROBOTS), default="sim")
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--experiment",
        choices=sorted(EXPERIMENT_WORLDS),
        default=DEFAULT_EXPERIMENT,
        help=(
            "serve the world of examples.EXPERIMENT (default: %(default)s, "
            "examples/worlds/hallway.toml), from the checkout holding this package "
            "or else the current directory"
        ),
    )
    where.add_argument("--world", help="serve this world file instead")
    parser.add_argument(
        "--seed",
        type=int,
        default=1,
        help=(
            "the simulator's random seed (default 1); the emulator's own: an "
            "experiment's --seed does not reach it over the wire"
        ),
    )
    parser.add_argument(
        "--keep-pose",
        action="store_true",
        help=(
            "a simulator's convenience, off by default: each new session (a new "
            "driver's HELLO) puts the simulated robot back at its world's start, at "
            "rest, odometry zeroed; with --keep-pose it stays where the last session "
            "left it, as a real robot does"
        ),
    )
    parser.add_argument(
        "--watchdog", type=float, default=2.0, help="stop after this silence (s); 0: never"
    )
    parser.add_argument("--log-level", default="WARNING")
    return parser.parse_args(argv)


def _one_line(error: BaseException) -> str:
    return "; ".join(line.strip() for line in str(error).splitlines() if line.strip())


async def _main(args: argparse.Namespace, serving: Serving) -> int:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        server = serve(
            serving.robot,
            args.port,
            baudrate=args.baudrate,
            watchdog=args.watchdog or None,
            on_session=serving.on_session,
        )
        async with server as served:
            print(f"emulator: serving {serving.about}", file=sys.stderr, flush=True)
            print(served.path, flush=True)
            await stop.wait()
            log.info("emulator: %s", served.emulator.stats)
    except (OSError, ValueError) as error:  # the port cannot be opened
        print(f"error: {args.port or 'a new pty'}: {_one_line(error)}", file=sys.stderr)
        return 2
    return 0


def main(argv: list[str] | None = None) -> None:
    """The command line; exits with status 2 and a one-line ``error: ...`` on stderr
    when the world or the port is no good."""
    args = parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr)
    try:
        serving = ROBOTS[args.robot](args)
    except (OSError, ValueError) as error:  # WorldError is a ValueError
        print(f"error: {_one_line(error)}", file=sys.stderr)
        sys.exit(2)
    status = asyncio.run(_main(args, serving))
    if status:
        sys.exit(status)
