"""The robot's side of the serial protocol: any :class:`~commanding_sensors.Robot`
served behind it, on a new pseudo-terminal or on a given port.

:class:`Emulator` is the controller's logic (sessions, at-most-once commands,
``STOP`` overtaking, the watchdog); :func:`serve` puts it on a link and owns its
tasks.  ``python -m commanding_sensors.emulator`` runs the simulator behind a new
pseudo-terminal and prints the port's path on the first line of its output.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys
from collections import OrderedDict
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass

from ..commands import Command, CommandName
from ..robot import INFRARED_COUNT, SONAR_COUNT, Robot, RobotError
from .codec import Codec, Malformed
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

log = logging.getLogger(__name__)

MEMORY = 64
"""How many commands' sequence numbers a session remembers."""
BUMPER_COUNT = 8


@dataclass
class EmulatorStats:
    requests: int = 0
    executed: int = 0
    """Commands carried out (each at most once per sequence number)."""
    duplicates: int = 0
    """Commands that came again and were answered from memory, not executed."""
    errors: int = 0
    """``ERROR`` replies sent."""
    watchdog_stops: int = 0
    sessions: int = 0


class Emulator:
    """Serves ``robot`` behind the protocol of ``docs/protocol.md``.

    ``watchdog``: seconds of silence after which an open session's robot is
    stopped (``None``: never).  Call :meth:`feed` with received bytes; replies go to
    the ``write`` callable given to :meth:`run`, which carries out the requests
    until it is cancelled.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        watchdog: float | None = 2.0,
        bumpers: int = BUMPER_COUNT,
        codec: Codec | None = None,
    ) -> None:
        self.robot = robot
        self.watchdog = watchdog
        self.bumpers = bumpers
        self.codec = codec or Codec()
        self.stats = EmulatorStats()
        self.connected = False
        self._memory: OrderedDict[int, bytes | None] = OrderedDict()
        self._queue: asyncio.Queue[tuple[int, Message]] = asyncio.Queue()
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
        if isinstance(message, Hello):
            self.connected = True
            self.stats.sessions += 1
            self._memory.clear()
        elif not self.connected:
            self._reply(seq, Error(ErrorCode.NOT_CONNECTED, "say HELLO first"))
            return
        if isinstance(message, Execute):
            if seq in self._memory:
                self.stats.duplicates += 1
                answer = self._memory[seq]
                if answer is not None:  # else: still in progress, its reply will come
                    self._send(answer)
                return
            self._memory[seq] = None
            while len(self._memory) > MEMORY:
                self._memory.popitem(last=False)
            if message.command.name is CommandName.STOP:
                task = asyncio.get_running_loop().create_task(self._handle(seq, message))
                self._stops.add(task)
                task.add_done_callback(self._stops.discard)
                return
        self._queue.put_nowait((seq, message))

    # ---- carrying out ------------------------------------------------------------

    async def run(self, write: Callable[[bytes], None]) -> None:
        """Carry out requests in order, replying through ``write``, until cancelled;
        the robot is stopped when it ends."""
        self._write = write
        self._heard = asyncio.get_running_loop().time()
        try:
            async with asyncio.TaskGroup() as group:
                if self.watchdog is not None:
                    group.create_task(self._watch(self.watchdog))
                while True:
                    seq, message = await self._queue.get()
                    await self._handle(seq, message)
        finally:
            self._write = None
            for task in list(self._stops):
                task.cancel()
            with contextlib.suppress(Exception):
                await asyncio.shield(self.robot.stop())

    async def _handle(self, seq: int, message: Message) -> None:
        try:
            reply = await self._carry_out(message)
        except RobotError as exc:
            reply = Error(ErrorCode.ROBOT_ERROR, str(exc))
        except Exception as exc:  # a bug behind the robot must not end the emulator
            log.exception("emulator: %s failed", message)
            reply = Error(ErrorCode.ROBOT_ERROR, f"{type(exc).__name__}: {exc}")
        frame = self._reply(seq, reply)
        if isinstance(message, Execute) and seq in self._memory:
            self._memory[seq] = frame

    async def _carry_out(self, message: Message) -> Reply:
        robot = self.robot
        now = asyncio.get_running_loop().time
        match message:
            case Hello(version):
                await robot.stop()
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
) -> AsyncIterator[Served]:
    """Serve ``robot`` on ``port``: a pyserial URL, an existing
    :class:`PseudoTerminal` (left open on exit, so a new emulator can take over the
    same "cable"), or ``None`` for a new pseudo-terminal (closed on exit).
    Leaving the block stops the robot and ends the emulator's tasks."""
    own = port is None
    where = PseudoTerminal() if port is None else port
    emulator = Emulator(robot, watchdog=watchdog)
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
            with contextlib.suppress(asyncio.CancelledError):
                await runner
    finally:
        if link is not None:
            link.close()
            await asyncio.sleep(0)  # let the transports finish closing
        if own and isinstance(where, PseudoTerminal):
            where.close()


# ---- the command line ----------------------------------------------------------


def _simulator(args: argparse.Namespace) -> Robot:
    from ..sim import SimulatedRobot, World

    return SimulatedRobot(World.from_toml(args.world), seed=args.seed, realtime=True)


def _recording(args: argparse.Namespace) -> Robot:
    from ..testing import RecordingRobot

    return RecordingRobot(keep=False)


ROBOTS: dict[str, Callable[[argparse.Namespace], Robot]] = {
    "sim": _simulator,
    "recording": _recording,
}
"""Robot factories by ``--robot`` name; add one to serve another robot."""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m commanding_sensors.emulator",
        description="Serve a robot behind the serial protocol; print the port's path.",
    )
    parser.add_argument("--port", help="serve on this pyserial URL (default: a new pty)")
    parser.add_argument("--baudrate", type=int, default=9600)
    parser.add_argument("--robot", choices=sorted(ROBOTS), default="sim")
    parser.add_argument("--world", default="examples/worlds/hallway.toml")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--watchdog", type=float, default=2.0, help="stop after this silence (s); 0: never"
    )
    parser.add_argument("--log-level", default="WARNING")
    return parser.parse_args(argv)


async def _main(args: argparse.Namespace) -> None:
    robot = ROBOTS[args.robot](args)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    async with serve(
        robot, args.port, baudrate=args.baudrate, watchdog=args.watchdog or None
    ) as served:
        print(served.path, flush=True)
        await stop.wait()
        s = served.emulator.stats
        log.info("emulator: %s", s)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr)
    asyncio.run(_main(args))
