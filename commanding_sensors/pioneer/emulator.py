"""The robot's side of ARCOS: any :class:`~commanding_sensors.Robot` (the simulator)
served as a Pioneer's firmware would serve itself, on a new pseudo-terminal or on
TCP (as MobileSim and AMRISim do, on port 8101).

Written from the protocol's facts (``docs/pioneer.md``), not from the driver: it
shares only the packet framing (:mod:`.protocol`, checked against the fact sheet's
test vectors) and writes its SIPs itself.  What it does:

- the connection: echoes SYNC0, SYNC1, SYNC2 in turn (SYNC2 with the robot's name,
  class and subclass); an out-of-turn SYNC starts over; OPEN starts the SIP stream
  every ``sip_period`` seconds (0.1); CLOSE stops the robot and the stream;
- the commands ENABLE, SONAR, SETO, VEL, RVEL, ROTATE, VEL2, DHEAD, HEAD, STOP,
  ESTOP, PULSE (the others are accepted and ignored);
- the firmware's watchdog: no valid packet for ``watchdog`` seconds (2) while open
  stops the robot;
- a packet with a bad checksum is dropped (and counted), as the firmware does.

The simulator turns in place: a DHEAD while VEL is set turns first and then goes on
at the VEL set point (a real Pioneer turns on an arc).  ``CONTROL`` in each SIP is
the heading set point (the last DHEAD/HEAD target, else the heading).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import struct
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from enum import StrEnum

from ..commands import Command
from ..description import RobotDescription
from ..lifetime import reap
from ..robot import Motion, Robot, RobotError, RobotState
from .link import PseudoTerminal, Transport
from .protocol import Op, Packet, PacketDecoder, decode_command, encode_packet
from .sip import HEADING_MODULO, P3DX, ArcosParams, bumper_bits

__all__ = ["DEFAULT_PORT", "ArcosEmulator", "EmulatorStats", "Served", "serve"]

log = logging.getLogger(__name__)

DEFAULT_PORT = 8101
"""The TCP port MobileSim and AMRISim serve their first robot on."""
BATTERY_DECIVOLTS = 130
SESSION_END = 0x100
"""Not a command: the job that stops the robot when a session ends."""
MAX_READINGS = 32
TURN_STALL = 1.0
"""Seconds a turn may make no headway before the emulator gives it up."""
"""Sonar readings in one SIP at most (the packet's 200 bytes hold more)."""


class Phase(StrEnum):
    SYNC = "sync"
    """Waiting for SYNC0, SYNC1, SYNC2 in turn."""
    READY = "ready"
    """Synced; waiting for OPEN."""
    OPEN = "open"


@dataclass
class EmulatorStats:
    packets: int = 0
    """Intact packets received."""
    checksum_errors: int = 0
    commands: dict[str, int] = field(default_factory=dict)
    """Commands carried out, by name (each as often as it arrived intact)."""
    sips: int = 0
    watchdog_stops: int = 0
    sessions: int = 0
    """OPENs received."""


class ArcosEmulator:
    """Serves ``robot`` behind ARCOS.  Give it the bytes received with :meth:`feed`
    and a ``write`` callable with :meth:`attach`; :meth:`run` carries out the
    commands, streams the SIPs and keeps the watchdog until it is cancelled."""

    def __init__(
        self,
        robot: Robot,
        *,
        params: ArcosParams = P3DX,
        name: str = "commanding-sensors",
        sip_period: float = 0.1,
        watchdog: float | None = 2.0,
    ) -> None:
        self.robot = robot
        self.params = params
        self.name = name
        self.sip_period = sip_period
        self.watchdog = watchdog
        self.stats = EmulatorStats()
        self.phase = Phase.SYNC
        self._expect = 0
        self._decoder = PacketDecoder()
        self._write: Callable[[bytes], None] | None = None
        self._jobs: asyncio.Queue[tuple[int, int | bytes | None]] = asyncio.Queue(maxsize=256)
        self._heard = 0.0
        self._tripped = False
        self.motors = False
        self.sonar = True
        self._vel = 0.0
        self._rvel = 0.0
        self._control: float | None = None
        """The heading set point (rad, odometry frame) while a DHEAD/HEAD is on."""
        self._turn_progress = (0.0, 0.0)
        """The heading a turn last made headway at, and when."""
        self._readings: dict[int, float] = {}
        self._state: RobotState | None = None
        self._opened = asyncio.Event()
        description = getattr(robot, "description", None)
        self._bumpers = (
            bumper_bits(description) if isinstance(description, RobotDescription) else None
        )
        """Where each of the robot's bumpers goes in a SIP (its description's names);
        ``None``: the first half on the front bar, the rest on the rear."""

    # ---- receiving ------------------------------------------------------------------

    def attach(self, write: Callable[[bytes], None] | None) -> None:
        """Where the robot's packets go (``None``: nowhere; the host hung up).  A new
        host starts from the sync."""
        self._write = write
        self._decoder = PacketDecoder()
        self._close_session("a new host" if write is not None else "the host hung up")

    def feed(self, data: bytes) -> None:
        now = asyncio.get_running_loop().time()
        for packet in self._decoder.feed(data, now):
            self.stats.packets += 1
            self._heard = now
            self._tripped = False
            self._receive(packet)
        self.stats.checksum_errors = self._decoder.stats.checksum_errors

    def _send(self, body: bytes) -> None:
        if self._write is not None:
            self._write(encode_packet(body))

    def _receive(self, packet: Packet) -> None:
        command = decode_command(packet)
        if command is None:
            log.debug("emulator: command %d with a malformed argument: ignored", packet.type)
            return
        op, arg = command.op, command.arg
        if self.phase is not Phase.OPEN:
            self._sync(op)
            return
        if op == Op.CLOSE:
            self._close_session("CLOSE")
            return
        try:
            self._jobs.put_nowait((op, arg))
        except asyncio.QueueFull:
            log.warning("emulator: command %d dropped: too many waiting", op)

    def _sync(self, op: int) -> None:
        if self.phase is Phase.READY:
            if op == Op.OPEN:
                self.phase = Phase.OPEN
                self.stats.sessions += 1
                self.motors = False
                self.sonar = True
                self._opened.set()
                log.info("emulator: open")
                return
            if op != Op.SYNC0:
                return
        if op == Op.SYNC0:
            self.phase, self._expect = Phase.SYNC, 0
        if op != self._expect or op > Op.SYNC2:
            self._expect = 0
            return
        if op == Op.SYNC2:
            names = (self.name, "Pioneer", self.params.name)
            self._send(bytes([op]) + b"".join(n.encode("latin-1") + b"\0" for n in names))
            self.phase = Phase.READY
        else:
            self._send(bytes([op]))
            self._expect = op + 1

    def _close_session(self, why: str) -> None:
        was_open = self.phase is Phase.OPEN
        self.phase, self._expect = Phase.SYNC, 0
        self._opened.clear()
        self._vel = self._rvel = 0.0
        self._control = None
        if was_open:
            log.info("emulator: closed (%s): stopping the robot", why)
            with contextlib.suppress(asyncio.QueueFull):
                self._jobs.put_nowait((SESSION_END, None))

    # ---- carrying out -----------------------------------------------------------------

    async def run(self) -> None:
        """Carry out commands, stream SIPs, keep the watchdog; until cancelled."""
        self._heard = asyncio.get_running_loop().time()
        async with asyncio.TaskGroup() as tasks:
            tasks.create_task(self._work(), name="arcos-commands")
            tasks.create_task(self._stream(), name="arcos-sips")
            tasks.create_task(self._fire_sonars(), name="arcos-sonars")
            if self.watchdog is not None:
                tasks.create_task(self._watch(self.watchdog), name="arcos-watchdog")

    async def _work(self) -> None:
        while True:
            op, arg = await self._jobs.get()
            try:
                await self._carry_out(op, arg)
            except RobotError as exc:
                log.warning("emulator: command %d failed: %s", op, exc)

    def _count(self, op: int) -> None:
        try:
            name = Op(op).name
        except ValueError:
            name = str(op)
        self.stats.commands[name] = self.stats.commands.get(name, 0) + 1

    async def _carry_out(self, op: int, arg: int | bytes | None) -> None:
        robot = self.robot
        value = arg if isinstance(arg, int) else 0
        if op == SESSION_END:
            await robot.stop()
            return
        self._count(op)
        if op in (Op.STOP, Op.ESTOP):
            self._vel = self._rvel = 0.0
            self._control = None
            if op == Op.ESTOP:
                await robot.stop()
            else:
                await robot.execute(Command.stop())
        elif op == Op.ENABLE:
            self.motors = value == 1
            if not self.motors:
                await robot.stop()
        elif op == Op.SONAR:
            self.sonar = value != 0
        elif op == Op.SETO:
            await robot.execute(Command.reset())
            self._control = None
        elif op == Op.VEL:
            self._vel = value / 1000
            if self._control is None:
                await self._drive()
        elif op in (Op.RVEL, Op.ROTATE):
            self._rvel = math.radians(value)
            self._control = None
            await self._drive()
        elif op == Op.VEL2:
            left, right = struct.unpack("bb", (value & 0xFFFF).to_bytes(2, "big"))
            left_mm, right_mm = left * self.params.vel2_divisor, right * self.params.vel2_divisor
            self._vel = (left_mm + right_mm) / 2 / 1000
            self._rvel = (right_mm - left_mm) / 2 * self.params.diff_conv
            self._control = None
            await self._drive()
        elif op in (Op.DHEAD, Op.HEAD):
            state = await robot.read_state()
            if op == Op.HEAD:
                value = round(math.degrees(_angle(math.radians(value) - state.pose.heading)))
            await self._turn(state, value)

    async def _drive(self) -> None:
        if not self.motors:
            return
        max_linear = self.params.max_speed_mm / 1000
        max_angular = math.radians(self.params.max_rotation_deg)
        linear = max(-max_linear, min(max_linear, self._vel))
        angular = max(-max_angular, min(max_angular, self._rvel))
        limits = getattr(self.robot, "limits", None)
        if limits is not None:
            linear = max(-limits.max_speed, min(limits.max_speed, linear))
            angular = max(-limits.max_angular, min(limits.max_angular, angular))
        await self.robot.execute(Command.velocity(linear, angular))

    async def _turn(self, state: RobotState, degrees: int) -> None:
        self._rvel = 0.0
        self._control = state.pose.heading + math.radians(degrees)
        self._turn_progress = (state.pose.heading, state.time)
        if not self.motors or degrees == 0:
            return
        turn = Command.turn_left if degrees > 0 else Command.turn_right
        await self.robot.execute(turn(float(min(abs(degrees), 360))))

    async def _stream(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            await self._opened.wait()
            started = loop.time()
            try:
                await self._send_sip()
            except RobotError as exc:
                log.warning("emulator: no SIP this period: %s", exc)
            await asyncio.sleep(max(0.0, self.sip_period - (loop.time() - started)))

    async def _send_sip(self) -> None:
        state = await self.robot.read_state()
        bumpers = await self.robot.read_bumpers()
        self._state = state
        if self._control is not None:
            if state.motion is not Motion.ROTATING or self._turn_stalled(state):
                self._control = None  # the turn is done (or blocked): on at the VEL set point
                await self._drive()
        if self.phase is not Phase.OPEN:
            return
        self._send(self._sip(state, bumpers.pressed))
        self.stats.sips += 1

    def _sip(self, state: RobotState, pressed: tuple[bool, ...]) -> bytes:
        """A standard SIP for ``state`` (the fact sheet's field order)."""
        p = self.params
        pose = state.pose
        x = round(pose.x * 1000 / p.dist_conv) & 0x7FFF
        y = round(pose.y * 1000 / p.dist_conv) & 0x7FFF
        heading = _heading_units(pose.heading, p.angle_conv)
        control = _heading_units(
            self._control if self._control is not None else pose.heading, p.angle_conv
        )
        half = state.angular / p.diff_conv  # mm/s: half the wheels' difference
        left = _i16(state.linear * 1000 / p.vel_conv - half)
        right = _i16(state.linear * 1000 / p.vel_conv + half)
        front, rear = self._bars(pressed)
        stalled = bool(any(pressed) and abs(self._vel) > 0 and abs(state.linear) < 0.005)
        stall_bumpers = int(stalled) | rear << 1 | int(stalled) << 8 | front << 9
        flags = int(self.motors) | (0b0110 if self.sonar else 0)
        readings = list(self._readings.items())[:MAX_READINGS]
        for number, _ in readings:
            del self._readings[number]
        kind = 0x32 if state.motion is Motion.STOPPED else 0x33
        body = struct.pack(
            "<BHHhhhBHhHBB",
            kind,
            x,
            y,
            heading,
            left,
            right,
            BATTERY_DECIVOLTS,
            stall_bumpers & 0xFFFF,
            control,
            flags,
            0,
            len(readings),
        )
        for number, metres in readings:
            mm = p.no_echo_mm if not math.isfinite(metres) else min(p.no_echo_mm, metres * 1000)
            body += struct.pack("<BH", number, round(mm / p.range_conv))
        body += bytes(5)  # grip state, analog port, analog, digital in, digital out
        body += struct.pack("<HBh", BATTERY_DECIVOLTS, 0, _i16(math.degrees(state.angular) * 10))
        return body

    def _turn_stalled(self, state: RobotState) -> bool:
        """Whether a turn has made no headway for :data:`TURN_STALL` seconds (the
        body against a wall): the heading servo gives up."""
        heading, since = self._turn_progress
        if abs(_angle(state.pose.heading - heading)) > math.radians(0.5):
            self._turn_progress = (state.pose.heading, state.time)
            return False
        return state.time - since > TURN_STALL

    def _bars(self, pressed: tuple[bool, ...]) -> tuple[int, int]:
        """The front and rear bumper bars' bits."""
        where = self._bumpers
        if where is None or len(where) != len(pressed):
            half = (len(pressed) + 1) // 2
            return _bits(pressed[:half]), _bits(pressed[half:])
        bars = {True: 0, False: 0}
        for (front, bit), on in zip(where, pressed, strict=True):
            if on:
                bars[front] |= 1 << bit
        return bars[True], bars[False]

    async def _fire_sonars(self) -> None:
        while True:
            await self._opened.wait()
            if not self.sonar:
                await asyncio.sleep(self.sip_period)
                continue
            try:
                scan = await self.robot.read_sonars()
            except RobotError as exc:
                log.warning("emulator: sonar ring failed: %s", exc)
                await asyncio.sleep(self.sip_period)
                continue
            for number, metres in enumerate(scan.ranges[:256]):
                self._readings[number] = metres

    async def _watch(self, silence: float) -> None:
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(silence / 8)
            quiet = loop.time() - self._heard
            if self.phase is Phase.OPEN and not self._tripped and quiet > silence:
                self._tripped = True
                self.stats.watchdog_stops += 1
                log.warning("emulator: no packet for %.1f s: the watchdog stops the robot", quiet)
                self._vel = self._rvel = 0.0
                self._control = None
                with contextlib.suppress(RobotError):
                    await self.robot.stop()


def _angle(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def _heading_units(heading: float, angle_conv: float) -> int:
    units = round(_angle(heading) / angle_conv)
    return (units + HEADING_MODULO // 2) % HEADING_MODULO - HEADING_MODULO // 2


def _i16(value: float) -> int:
    return max(-0x8000, min(0x7FFF, round(value)))


def _bits(pressed: tuple[bool, ...]) -> int:
    return sum(1 << i for i, on in enumerate(pressed[:7]) if on)


@dataclass
class Served:
    """What :func:`serve` yields: where a host connects (a pty's path or
    ``tcp://host:port``) and the emulator."""

    path: str
    emulator: ArcosEmulator


@contextlib.asynccontextmanager
async def serve(
    robot: Robot,
    tcp: tuple[str, int] | None = None,
    *,
    params: ArcosParams = P3DX,
    watchdog: float | None = 2.0,
    sip_period: float = 0.1,
) -> AsyncIterator[Served]:
    """Serve ``robot`` over ARCOS on a new pseudo-terminal, or on TCP at ``tcp``
    (``(host, port)``; port 0 picks a free one).  One host at a time: a new TCP
    connection replaces the last.  Leaving the block stops the robot and ends the
    emulator's tasks."""
    emulator = ArcosEmulator(robot, params=params, watchdog=watchdog, sip_period=sip_period)
    runner = asyncio.get_running_loop().create_task(emulator.run(), name="arcos-emulator")
    pty: PseudoTerminal | None = None
    server: asyncio.Server | None = None
    transport: Transport | None = None
    hosts: set[_Host] = set()
    try:
        if tcp is None:
            pty = PseudoTerminal()
            transport = await pty.open(emulator.feed, lambda exc: None)
            emulator.attach(transport.write)
            where = pty.path
        else:
            server = await asyncio.get_running_loop().create_server(
                lambda: _Host(emulator, hosts), tcp[0], tcp[1]
            )
            host, port = server.sockets[0].getsockname()[:2]
            where = f"tcp://{host}:{port}"
        yield Served(where, emulator)
    finally:
        emulator.attach(None)
        if server is not None:
            server.close()
            for host in list(hosts):
                host.close()
        await reap(runner, "arcos emulator")
        with contextlib.suppress(RobotError):
            await robot.stop()
        if transport is not None:
            transport.close()
            await asyncio.sleep(0)
        if pty is not None:
            pty.close()
        if server is not None:
            await server.wait_closed()


class _Host(asyncio.Protocol):
    """One TCP host: the newest connection (of ``live``, the server's) is the one
    the emulator serves."""

    def __init__(self, emulator: ArcosEmulator, live: set[_Host]) -> None:
        self.emulator = emulator
        self.live = live
        self.transport: asyncio.Transport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        for other in list(self.live):
            other.close()
        self.transport = transport
        self.live.add(self)
        self.emulator.attach(transport.write)

    def data_received(self, data: bytes) -> None:
        if self in self.live:
            self.emulator.feed(data)

    def connection_lost(self, exc: Exception | None) -> None:
        if self in self.live:
            self.live.discard(self)
            self.emulator.attach(None)

    def close(self) -> None:
        self.live.discard(self)
        if self.transport is not None:
            self.transport.close()
