"""The robot's side of the Create 2 Open Interface: any
:class:`~commanding_sensors.Robot` (the simulated Create 2) served over the OI, on a
new pseudo-terminal or a given port.

:class:`Create2Emulator` is the OI's logic over a robot: the modes and Safe mode's
fall back, Drive (137) with its radius semantics and Drive Direct (145) as the
robot's ``VELOCITY``, Sensors (142), Query List (149) and Stream (148, a frame
every 15 ms) for every packet id (groups 0-6, 100, 101, 106, 107 included),
Pause/Resume (150).  Every other opcode of the specification is read with its
arguments and skipped (songs, LEDs, digit LEDs, schedules: nothing to act on), so
a host that sends them stays in step; an unknown opcode is logged and skipped.

What it reports is sampled from the robot every 15 ms: the encoder counts from the
robot's odometry (each wheel's travel, 16-bit counters that roll over), the light
bumper from its infrared ranges (:class:`~.light.LightBumpModel`), bumps from its
bumpers (left, right), and cliffs and wheel drops from ``hazards`` (a callable; a
simulator's cliff sensors).  :func:`serve_create2` puts it on a link and owns its
tasks.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import AsyncIterator, Callable, Sequence
from dataclasses import dataclass, field

from ..commands import Command
from ..robot import Robot, RobotError
from ..serial.link import PseudoTerminal, serve_link
from . import oi
from .light import LightBumpModel
from .oi import Hazards, Mode, ModeMachine, OICommand, Opcode, Packet

log = logging.getLogger(__name__)

BANNER = b"bl-start\r\nSTR730\r\nemulated Create 2 (commanding-sensors); firmware r3.4.1\r\n"
"""What Reset (7) prints, as the robot prints its boot banner."""
QUEUE = 256
"""Commands held while the robot is busy; past it a command is dropped and logged."""


NO_HAZARD = Hazards()
HazardSource = Callable[[], Hazards]
"""The cliff sensors and wheel drops now (the bumps come from the robot's bumpers)."""


@dataclass
class EmulatorStats:
    commands: int = 0
    skipped: int = 0
    """Commands of the specification read and not acted on (songs, LEDs...)."""
    ignored: int = 0
    """Commands the mode did not allow (driving in Passive mode)."""
    dropped: int = 0
    frames: int = 0
    replies: int = 0
    fallbacks: int = 0
    counts: dict[str, int] = field(default_factory=dict)


class Create2Emulator:
    """The OI in front of ``robot``.  :meth:`feed` takes the bytes a host sent;
    :meth:`run` (one task) carries the commands out in order and streams; what it
    sends goes to the ``write`` given to :meth:`run`."""

    def __init__(
        self,
        robot: Robot,
        *,
        hazards: HazardSource | None = None,
        light: LightBumpModel | None = None,
        wheel_base: float = oi.WHEEL_BASE,
        period: float = oi.STREAM_PERIOD,
    ) -> None:
        self.robot = robot
        self.hazards = hazards or (lambda: NO_HAZARD)
        self.light = light or LightBumpModel()
        self.wheel_base = wheel_base
        self.period = period
        self.modes = ModeMachine()
        self.decoder = oi.CommandDecoder()
        self.stats = EmulatorStats()
        self.stream_ids: list[int] = []
        self.streaming = False
        self.values: dict[int, int] = {
            Packet.VOLTAGE: 15800,
            24: 25,  # temperature, C
            25: 2500,  # charge, mAh
            26: 3000,  # capacity, mAh
            Packet.CHARGING_STATE: 0,
        }
        """Every packet's newest value (a packet not here reads 0)."""
        self._queue: asyncio.Queue[OICommand] = asyncio.Queue(QUEUE)
        self._write: Callable[[bytes], None] | None = None
        self._counts = [0.0, 0.0]
        """Encoder counts (left, right), unwrapped."""
        self._pose: tuple[float, float, float] | None = None

    @property
    def mode(self) -> Mode:
        return self.modes.mode

    def feed(self, data: bytes) -> None:
        """Bytes from the host (on the event loop's callback)."""
        for command in self.decoder.feed(data):
            try:
                self._queue.put_nowait(command)
            except asyncio.QueueFull:
                self.stats.dropped += 1
                log.warning("create2 emulator: %s dropped, %d queued", command.opcode.name, QUEUE)

    async def run(self, write: Callable[[bytes], None]) -> None:
        """Carry commands out and stream until cancelled; the robot is stopped on
        the way out."""
        self._write = write
        try:
            async with asyncio.TaskGroup() as tasks:
                tasks.create_task(self._obey(), name="create2-emulator-commands")
                tasks.create_task(self._tick(), name="create2-emulator-stream")
        finally:
            with contextlib.suppress(RobotError):
                await self.robot.stop()

    # ---- commands ----------------------------------------------------------------

    async def _obey(self) -> None:
        while True:
            command = await self._queue.get()
            self.stats.commands += 1
            name = command.opcode.name
            self.stats.counts[name] = self.stats.counts.get(name, 0) + 1
            try:
                await self._carry_out(command)
            except RobotError as exc:
                log.warning("create2 emulator: %s: the robot failed: %s", name, exc)

    async def _carry_out(self, command: OICommand) -> None:
        op, args = command.opcode, command.args
        if not self.modes.accepts(op):
            self.stats.ignored += 1
            log.debug("create2 emulator: %s ignored in %s mode", op.name, self.mode.name)
            return
        before = self.mode
        after = self.modes.command(op)
        if after is not before:
            log.info("create2 emulator: %s: %s -> %s", op.name, before.name, after.name)
            if after in (Mode.PASSIVE, Mode.OFF):
                await self._drive(0, 0)
            if after is Mode.OFF:
                self.streaming = False
        match op:
            case Opcode.RESET:
                self.stream_ids = []
                self._send(BANNER)
            case Opcode.DRIVE:
                velocity, radius = _i16_pair(args)
                self.values[Packet.REQUESTED_VELOCITY] = velocity
                self.values[Packet.REQUESTED_RADIUS] = radius
                await self._drive(*oi.drive_wheels(args, self.wheel_base))
            case Opcode.DRIVE_DIRECT:
                await self._drive(*oi.drive_direct_wheels(args))
            case Opcode.SENSORS:
                await self._answer([args[0]])
            case Opcode.QUERY_LIST:
                await self._answer(list(args[1:]))
            case Opcode.STREAM:
                ids = list(args[1:])
                try:
                    size = oi.stream_frame_bytes(ids)
                except KeyError as exc:
                    log.warning("create2 emulator: stream of unknown packet %s refused", exc)
                    return
                if size > 255 + 3:
                    log.warning("create2 emulator: a %d-byte stream frame refused", size)
                    return
                self.stream_ids, self.streaming = ids, bool(ids)
                self.values[38] = len(ids)
            case Opcode.PAUSE_RESUME_STREAM:
                self.streaming = bool(args[0]) and bool(self.stream_ids)
            case Opcode.BAUD:
                log.info("create2 emulator: Baud code %d noted (a pty has no baud rate)", args[0])
            case (
                Opcode.START | Opcode.SAFE | Opcode.FULL | Opcode.CONTROL | Opcode.STOP
                | Opcode.POWER
            ):  # fmt: skip
                pass
            case _:
                self.stats.skipped += 1
                log.debug("create2 emulator: %s (%d argument bytes) skipped", op.name, len(args))

    async def _drive(self, right: int, left: int) -> None:
        self.values[Packet.REQUESTED_RIGHT_VELOCITY] = right
        self.values[Packet.REQUESTED_LEFT_VELOCITY] = left
        linear = (right + left) / 2 / 1000
        angular = (right - left) / 1000 / self.wheel_base
        if right == left == 0:
            await self.robot.stop()
            return
        limits = self.robot.limits  # a simulated LABMATE cannot spin as fast as a Create
        linear = max(-limits.max_speed, min(limits.max_speed, linear))
        angular = max(-limits.max_angular, min(limits.max_angular, angular))
        await self.robot.execute(Command.velocity(linear, angular))

    async def _answer(self, ids: Sequence[int]) -> None:
        try:
            reply = oi.encode_packets(ids, self.values)
        except KeyError as exc:
            log.warning("create2 emulator: no packet %s: no reply", exc)
            return
        self.stats.replies += 1
        self._send(reply)

    def _send(self, data: bytes) -> None:
        if self._write is not None:
            self._write(data)

    # ---- sampling and streaming ------------------------------------------------------

    async def _tick(self) -> None:
        loop = asyncio.get_running_loop()
        next_at = loop.time()
        while True:
            try:
                await self._sample()
            except RobotError as exc:
                log.warning("create2 emulator: reading the robot failed: %s", exc)
            if self.streaming and self.mode is not Mode.OFF:
                self.stats.frames += 1
                self._send(oi.encode_stream_frame(self.stream_ids, self.values))
            next_at = max(next_at + self.period, loop.time())
            await asyncio.sleep(next_at - loop.time())

    async def _sample(self) -> None:
        robot = self.robot
        state = await robot.read_state()
        self._odometer(state.pose)
        infrared = await robot.read_infrared()
        bumpers = await robot.read_bumpers()
        hazard = self.hazards()
        v = self.values
        v[Packet.LEFT_ENCODER] = round(self._counts[0]) % 65536
        v[Packet.RIGHT_ENCODER] = round(self._counts[1]) % 65536
        bits = 0
        pressed = bumpers.pressed
        if len(pressed) == 2:
            bits |= (oi.BUMP_LEFT if pressed[0] else 0) | (oi.BUMP_RIGHT if pressed[1] else 0)
        elif any(pressed):  # a body with another bumper layout: both
            bits |= oi.BUMP_LEFT | oi.BUMP_RIGHT
        bits |= (oi.DROP_LEFT if hazard.wheel_drops[0] else 0) | (
            oi.DROP_RIGHT if hazard.wheel_drops[1] else 0
        )
        v[Packet.BUMPS_WHEEL_DROPS] = bits
        for packet, cliff in zip(oi.CLIFFS, hazard.cliffs, strict=True):
            v[packet] = int(cliff)
        signals = [self.light.signal_of(r) for r in infrared.ranges[:6]]
        signals += [0] * (6 - len(signals))
        light_bits = 0
        for i, (packet, signal) in enumerate(zip(oi.LIGHT_BUMP_SIGNALS, signals, strict=True)):
            v[packet] = signal
            if signal >= self.light.floor:
                light_bits |= 1 << i
        v[Packet.LIGHT_BUMPER] = light_bits
        if self.modes.hazard(any(hazard.cliffs), any(hazard.wheel_drops)):
            self.stats.fallbacks += 1
            log.warning("create2 emulator: Safe mode fell back to Passive: %s", hazard)
            await self._drive(0, 0)
        v[Packet.OI_MODE] = int(self.mode)

    def _odometer(self, pose: tuple[float, float, float]) -> None:
        """Each wheel's travel since the last sample, from the odometry's change:
        the forward part of the displacement and the change of heading."""
        if self._pose is not None:
            x0, y0, h0 = self._pose
            x1, y1, h1 = pose
            dtheta = math.remainder(h1 - h0, math.tau)
            middle = h0 + dtheta / 2
            ds = (x1 - x0) * math.cos(middle) + (y1 - y0) * math.sin(middle)
            half = dtheta * self.wheel_base / 2
            self._counts[0] += (ds - half) / oi.METRES_PER_COUNT
            self._counts[1] += (ds + half) / oi.METRES_PER_COUNT
        self._pose = (pose[0], pose[1], pose[2])


def _i16_pair(args: bytes) -> tuple[int, int]:
    a = int.from_bytes(args[0:2], "big", signed=True)
    b = int.from_bytes(args[2:4], "big", signed=True)
    return a, b


@dataclass
class Served:
    """What :func:`serve_create2` yields: the port a driver opens, and the emulator."""

    path: str
    emulator: Create2Emulator


@contextlib.asynccontextmanager
async def serve_create2(
    robot: Robot,
    port: str | PseudoTerminal | None = None,
    *,
    baudrate: int = oi.BAUDRATE,
    hazards: HazardSource | None = None,
    light: LightBumpModel | None = None,
) -> AsyncIterator[Served]:
    """Serve ``robot`` over the OI on ``port`` (a pyserial URL, a
    :class:`PseudoTerminal` left open on exit, or ``None`` for a new one closed on
    exit).  Leaving the block stops the robot and ends the emulator's task."""
    emulator = Create2Emulator(robot, hazards=hazards, light=light)
    async with serve_link(
        port, emulator.feed, emulator.run, baudrate=baudrate, name="create2 emulator"
    ) as path:
        yield Served(path, emulator)
