"""The driver: a :class:`~commanding_sensors.Robot` speaking ARCOS to a Pioneer
(P3-DX by default) over a serial port or TCP.

``async with PioneerRobot("/dev/ttyUSB0") as robot:`` (or ``"tcp://127.0.0.1:8101"``
for MobileSim / AMRISim / our emulator) opens the port, syncs, opens the robot,
enables the motors and the sonars, and returns once the first SIP has come;
leaving the block sends STOP and CLOSE and closes the port.

A thin asyncio shell around the sans-I/O core: received bytes go through the
:class:`~.protocol.PacketDecoder` and the :class:`~.connection.Connection` on the
event loop's callback; SIPs update the state, the bumpers and the sonar table.
One owned task (the *link keeper*) connects, sends ``PULSE`` when nothing was sent
for ``pulse`` seconds (so a hung host, which sends nothing, is stopped by the
firmware's watchdog), declares the link down when no SIP came for ``sip_timeout``
seconds, and reconnects with exponential backoff.

ARCOS acknowledges no command.  :meth:`execute` sends a command once (never again)
and returns only when a SIP that came after it *reflects* it (the wheels' speeds
moving to the new set point or there, the heading set point in ``CONTROL`` at the
new heading, the odometry at zero after ``SETO``); if none does within
``confirm_timeout``, or the link goes down first, it raises :class:`RobotError`:
the server's verdict is then ``failed``, never a false ``accepted``.  See
``docs/pioneer.md``, "Truthful verdicts".
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

from ..commands import Command, CommandName
from ..description import RobotDescription, load_description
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
from .connection import Connection
from .link import Transport, open_transport, split_tcp
from .protocol import Op, PacketDecoder, encode_command
from .sip import P3DX, ArcosParams, Odometry, Sip, bumper_bits, decode_sip, velocities

__all__ = ["HOSTBAUD_CODES", "LinkState", "PioneerRobot", "PioneerStats"]

log = logging.getLogger(__name__)

HOSTBAUD_CODES = {9600: 0, 19200: 1, 38400: 2, 57600: 3, 115200: 4}
"""HOSTBAUD's argument for each baud rate."""
BITS_PER_BYTE = 10

SPEED_TOLERANCE = 0.02
"""m/s: a wheel speed this close to its set point is there."""
ANGULAR_TOLERANCE = math.radians(2.0)
"""rad/s."""
HEADING_TOLERANCE = math.radians(5.0)
"""rad: the heading set point this close to the expected one reflects a DHEAD."""
RESET_TOLERANCE_MM = 50.0
STILL = 0.01


_OP_NAMES = {int(op): op.name for op in Op}
"""(An alias has no name of its own: 0 is PULSE, also as SYNC0.)"""


@dataclass
class PioneerStats:
    """Counted since the driver was made."""

    packets_sent: int = 0
    sent: dict[str, int] = field(default_factory=dict)
    """Packets sent, by command name (``PULSE``, ``VEL``, ...)."""
    bytes_received: int = 0
    sips: int = 0
    checksum_errors: int = 0
    skipped_bytes: int = 0
    pulses: int = 0
    commands: int = 0
    """Commands sent (each once: a command is never sent again)."""
    confirmed: int = 0
    unconfirmed: int = 0
    """Commands no SIP reflected in time (``RobotError``, never retried)."""
    syncs: int = 0
    """Sync sequences started."""
    recoveries: int = 0
    """Times a robot left open was closed before syncing again."""
    link_losses: int = 0
    reconnects: int = 0


@dataclass(frozen=True, slots=True)
class _Seen:
    """One SIP as the driver keeps it."""

    time: float
    sip: Sip
    pose: Pose
    linear: float
    angular: float


Check = Callable[[_Seen], bool]


class PioneerRobot(LinkKeeper):
    """Implements :class:`~commanding_sensors.Robot` over ARCOS.

    ``port``: ``tcp://host:port`` or a serial device / pyserial URL, opened at
    ``baudrate`` (9600 is every Pioneer's start); ``switch_baud``: after opening,
    ask the robot for this rate with HOSTBAUD (serial only; reverts when no SIP
    comes at the new rate).  ``description``: the robot (its sonars, bumpers and
    limits; the shipped ``p3dx`` by default); ``params``: its firmware's conversion
    factors (the P3-DX's by default).  ``sip_timeout``: seconds without a SIP after
    which the link is down.  ``pulse``: seconds of silence before a ``PULSE``.
    ``confirm_timeout``: how long a command waits for a SIP that reflects it.
    ``backoff``: first and longest wait between reconnections.
    ``connect_timeout``: how long entering the ``async with`` waits for the first
    SIP.  ``on_link`` is called with each new :class:`LinkState`.
    """

    def __init__(
        self,
        port: str,
        baudrate: int = 9600,
        *,
        switch_baud: int | None = None,
        description: RobotDescription | None = None,
        params: ArcosParams = P3DX,
        limits: RobotLimits | None = None,
        sip_timeout: float = 1.0,
        pulse: float = 0.5,
        confirm_timeout: float = 1.0,
        sync_timeout: float = 1.0,
        backoff: tuple[float, float] = (0.2, 5.0),
        connect_timeout: float = 10.0,
        on_link: Callable[[LinkState], None] | None = None,
    ) -> None:
        split_tcp(port)  # a tcp:// URL without a port fails here, where it enters
        if switch_baud is not None and switch_baud not in HOSTBAUD_CODES:
            raise ValueError(f"switch_baud {switch_baud}: one of {sorted(HOSTBAUD_CODES)}")
        self.port = port
        self.label = f"pioneer {port}"
        self.baudrate = baudrate
        self.switch_baud = switch_baud
        self.params = params
        self.description = description or load_description("p3dx")
        if limits is None:
            own = self.description.robot_limits()
            limits = RobotLimits(
                max_speed=min(own.max_speed, params.max_speed_mm / 1000),
                max_angular=min(own.max_angular, math.radians(params.max_rotation_deg)),
                min_turn=max(own.min_turn, 1.0),
                max_turn=min(own.max_turn, 180.0),
            )
        self.limits = limits
        """What the robot can do (the server checks commands against these): the
        description's, within the firmware's maxima; DHEAD carries whole degrees,
        a turn of at most half a turn."""
        self.sip_timeout = sip_timeout
        self.pulse = pulse
        self.confirm_timeout = confirm_timeout
        self.stop_confirm_timeout = min(confirm_timeout, 0.4)
        """How long :meth:`stop` waits for its SIP: within the server's stop bound."""
        self.sync_timeout = sync_timeout
        self.backoff = backoff
        self.connect_timeout = connect_timeout
        self.on_link = on_link
        self.stats = PioneerStats()
        self.link = LinkState.CLOSED
        self.connection = Connection()
        self.decoder = PacketDecoder()
        self.odometry = Odometry(params)
        self._transport: Transport | None = None
        self._keeper: asyncio.Task[None] | None = None
        self._changed = asyncio.Event()
        """Set (and replaced) at every SIP and every change of the link."""
        self._why = "not opened yet"
        self._outage = False
        self._seen: _Seen | None = None
        self._last_sent = 0.0
        sonars = len(self.description.sonars)
        self._ranges = [math.inf] * sonars
        self._fired = [0.0] * sonars
        self._bumpers = bumper_bits(self.description)
        self._sonar_seq = 0
        self._checks: list[tuple[Check, asyncio.Future[None]]] = []
        self._turn: tuple[float, bool] | None = None
        """A DHEAD in progress: its target heading (rad) and whether rotation was seen."""
        self._resetting = False
        self._connected_once = False
        self._setpoint: tuple[float | None, float | None] = (0.0, 0.0)
        """The speeds (m/s, rad/s) the robot was last confirmed to be set to
        (``None``: not known, after a command no SIP confirmed)."""

    @property
    def name(self) -> str:
        """The robot's name, from the SYNC2 echo."""
        return self.connection.name

    # ---- the link ---------------------------------------------------------------

    def _set_link(self, state: LinkState, why: str = "") -> None:
        if state is self.link:
            return
        if state is LinkState.DOWN and self.link is LinkState.UP:
            self.stats.link_losses += 1
        if state is LinkState.DOWN:
            # Once per outage; each further failed attempt at debug level.
            level = logging.DEBUG if self._outage else logging.WARNING
            self._outage = True
        else:
            quiet = self._outage and state is LinkState.CONNECTING
            level = logging.DEBUG if quiet else logging.INFO
            self._outage = self._outage and state is not LinkState.UP
        log.log(level, "pioneer %s: link %s%s", self.port, state, f" ({why})" if why else "")
        self.link = state
        self._why = why
        self._wake()
        if state is not LinkState.UP:
            self._fail_checks(f"link {state} ({why})")
        if self.on_link is not None:
            self.on_link(state)

    def _wake(self) -> None:
        self._changed.set()
        self._changed = asyncio.Event()

    def _send(self, packets: list[bytes]) -> None:
        transport = self._transport
        if transport is None:
            return
        sent = self.stats.sent
        for packet in packets:
            transport.write(packet)
            self.stats.packets_sent += 1
            name = _OP_NAMES.get(packet[3], str(packet[3]))
            sent[name] = sent.get(name, 0) + 1
        if packets:
            self._last_sent = asyncio.get_running_loop().time()

    def _on_data(self, data: bytes) -> None:
        now = asyncio.get_running_loop().time()
        self.stats.bytes_received += len(data)
        for packet in self.decoder.feed(data, now):
            recoveries = self.connection.recoveries
            self._send(self.connection.receive(packet))
            self.stats.recoveries += self.connection.recoveries - recoveries
            if self.connection.delivered is not None:
                sip = decode_sip(packet.type, packet.data)
                if sip is not None:
                    self._on_sip(sip, now)
        self.stats.checksum_errors = self.decoder.stats.checksum_errors
        self.stats.skipped_bytes = self.decoder.stats.skipped_bytes

    def _on_lost(self, exc: Exception | None) -> None:
        self._transport = None
        self.connection.lost()
        if self.link in (LinkState.UP, LinkState.CONNECTING):
            self._set_link(LinkState.DOWN, f"port lost: {exc}" if exc else "port closed")
        self._wake()

    async def _keep_link(self) -> None:
        wait = self.backoff[0]
        while True:
            self._set_link(LinkState.CONNECTING, "syncing")
            if await self._connect():
                if self._connected_once:
                    self.stats.reconnects += 1
                self._connected_once = True
                wait = self.backoff[0]
                self._set_link(LinkState.UP)
                await self._while_up()
            await asyncio.sleep(wait)
            wait = min(wait * 2, self.backoff[1])

    async def _connect(self) -> bool:
        loop = asyncio.get_running_loop()
        if self._transport is None:
            try:
                async with asyncio.timeout(self.connect_timeout):
                    self._transport = await open_transport(
                        self.port, self._on_data, self._on_lost, baudrate=self.baudrate
                    )
            except (OSError, TimeoutError) as exc:
                self._set_link(LinkState.DOWN, f"cannot open: {exc}")
                return False
        # A reconnection goes on from the last known pose (the robot was stopped).
        self.odometry.rebase(self.odometry.pose if self._connected_once else Pose(0, 0, 0))
        self._seen = None
        self._setpoint = (0.0, 0.0)  # opening (after CLOSE, or a watchdog stop): at rest
        self.connection = Connection()
        self.stats.syncs += 1
        self._send(self.connection.start())
        deadline = loop.time() + 4 * self.sync_timeout
        step_deadline = loop.time() + self.sync_timeout
        while self._seen is None:
            now = loop.time()
            if self._transport is None or now >= deadline:
                self._set_link(LinkState.DOWN, f"no answer to sync ({self.connection.state})")
                self._send(self.connection.close())
                return False
            if now >= step_deadline:
                self._send(self.connection.timeout())
                step_deadline = now + self.sync_timeout
            changed = self._changed
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(min(step_deadline, deadline) - now):
                    await changed.wait()
        log.info(
            "pioneer %s: connected to %r (%s %s)",
            self.port,
            self.connection.name,
            self.connection.robot_class,
            self.connection.subclass,
        )
        if self.switch_baud is not None and self.switch_baud != self.baudrate:
            await self._switch_baud(self.switch_baud)
        return True

    async def _switch_baud(self, baud: int) -> None:
        """HOSTBAUD, then the port to the new rate; back to the old one if no SIP
        comes at the new rate within 0.9 s (as ARIA does)."""
        transport = self._transport
        if transport is None or not transport.is_serial:
            return
        self._send([encode_command(Op.HOSTBAUD, HOSTBAUD_CODES[baud])])
        await asyncio.sleep(9 * BITS_PER_BYTE / self.baudrate + 0.05)  # let it leave
        transport.set_baudrate(baud)
        if await self._next_sip(0.9) is None:
            log.warning("pioneer %s: no SIP at %d baud; back to %d", self.port, baud, self.baudrate)
            transport.set_baudrate(self.baudrate)
        else:
            log.info("pioneer %s: now at %d baud", self.port, baud)

    async def _next_sip(self, within: float) -> _Seen | None:
        seen = self._seen
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(within):
                while self._seen is seen:
                    await self._changed.wait()
        return self._seen if self._seen is not seen else None

    async def _while_up(self) -> None:
        loop = asyncio.get_running_loop()
        while self.link is LinkState.UP:
            now = loop.time()
            last_sip = self._seen.time if self._seen is not None else now
            if now - last_sip > self.sip_timeout:
                self.connection.timeout()
                self._set_link(LinkState.DOWN, f"no SIP for {now - last_sip:.1f} s")
                return
            if self._transport is None:
                return
            if now - self._last_sent >= self.pulse:
                self._send([encode_command(Op.PULSE)])
                self.stats.pulses += 1
            wake = min(last_sip + self.sip_timeout, self._last_sent + self.pulse)
            changed = self._changed
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(max(0.0, wake - loop.time()) + 0.001):
                    await changed.wait()

    # ---- SIPs ---------------------------------------------------------------------

    def _on_sip(self, sip: Sip, now: float) -> None:
        self.stats.sips += 1
        if self._resetting and self._looks_reset(sip):
            self.odometry.rebase(Pose(0.0, 0.0, 0.0))
        pose = self.odometry.update(sip)
        linear, angular = velocities(sip, self.params)
        seen = _Seen(now, sip, pose, linear, angular)
        self._seen = seen
        for number, value in sip.sonars:
            if 0 <= number < len(self._ranges):
                mm = value * self.params.range_conv
                self._ranges[number] = math.inf if mm >= self.params.no_echo_mm else mm / 1000
                self._fired[number] = now
        if sip.sonars:
            self._sonar_seq += 1
        if self._turn is not None:
            target, rotated = self._turn
            rotated = rotated or abs(angular) > 5 * STILL
            done = abs(pose.heading - target) < math.radians(2.0) and abs(angular) < 0.1
            self._turn = None if done or (rotated and abs(angular) < STILL) else (target, rotated)
        for check, future in list(self._checks):
            if not future.done() and check(seen):
                future.set_result(None)
        self._wake()

    def _looks_reset(self, sip: Sip) -> bool:
        near = RESET_TOLERANCE_MM / self.params.dist_conv
        x = min(sip.x, 0x8000 - sip.x)
        y = min(sip.y, 0x8000 - sip.y)
        heading = min(sip.heading % 4096, 4096 - sip.heading % 4096)
        return x <= near and y <= near and heading * self.params.angle_conv < HEADING_TOLERANCE

    def _fail_checks(self, why: str) -> None:
        for _, future in self._checks:
            if not future.done():
                future.set_exception(RobotError(f"not confirmed: {why}"))

    # ---- commands -----------------------------------------------------------------

    def _packets_for(self, command: Command) -> list[bytes]:
        name = command.name
        if name is CommandName.RESET:
            return [encode_command(Op.SETO)]
        if name is CommandName.STOP:
            return [encode_command(Op.VEL, 0), encode_command(Op.RVEL, 0)]
        if name in (CommandName.GO_FRWD, CommandName.GO_BKWD):
            assert command.speed is not None
            mm = round(command.speed * 1000)
            return [encode_command(Op.VEL, mm if name is CommandName.GO_FRWD else -mm)]
        if name is CommandName.VELOCITY:
            assert command.linear is not None and command.angular is not None
            return [
                encode_command(Op.VEL, round(command.linear * 1000)),
                encode_command(Op.RVEL, round(math.degrees(command.angular))),
            ]
        assert command.angle is not None  # TURN-LEFT, TURN-RIGHT
        degrees = max(1, round(command.angle))
        return [encode_command(Op.DHEAD, degrees if name is CommandName.TURN_LEFT else -degrees)]

    def _targets(self, command: Command) -> tuple[float | None, float | None]:
        """The set points (m/s, rad/s; ``None``: unchanged) ``command`` gives the
        robot, as the wire rounds them."""
        name = command.name
        if name is CommandName.STOP:
            return 0.0, 0.0
        if name in (CommandName.GO_FRWD, CommandName.GO_BKWD):
            assert command.speed is not None
            sign = 1 if name is CommandName.GO_FRWD else -1
            return sign * round(command.speed * 1000) / 1000, None
        if name is CommandName.VELOCITY:
            assert command.linear is not None and command.angular is not None
            return (
                round(command.linear * 1000) / 1000,
                math.radians(round(math.degrees(command.angular))),
            )
        if name in (CommandName.TURN_LEFT, CommandName.TURN_RIGHT):
            return None, 0.0  # the heading servo ends the turn at rest
        return None, None

    def _check_for(self, command: Command, before: _Seen) -> Check:
        """What a SIP shows once the robot has taken ``command``."""
        name = command.name
        if name is CommandName.RESET:
            return lambda seen: self._looks_reset(seen.sip)
        if name in (CommandName.TURN_LEFT, CommandName.TURN_RIGHT):
            assert command.angle is not None
            degrees = max(1, round(command.angle))
            turn = math.radians(degrees if name is CommandName.TURN_LEFT else -degrees)
            target = self.params.angle_conv * before.sip.heading + turn
            slack = HEADING_TOLERANCE + abs(before.angular) * 0.2

            def heading_set(seen: _Seen) -> bool:
                control = self.params.angle_conv * seen.sip.control
                return abs(_angle(control - target)) <= slack

            return heading_set
        linear, angular = self._targets(command)
        old_linear, old_angular = self._setpoint

        def check(seen: _Seen) -> bool:
            ok = True
            if linear is not None:
                stalled = seen.sip.left_stall or seen.sip.right_stall
                ok = stalled or _reflects(
                    seen.linear, before.linear, linear, old_linear, SPEED_TOLERANCE
                )
            if angular is not None:
                ok = ok and _reflects(
                    seen.angular, before.angular, angular, old_angular, ANGULAR_TOLERANCE
                )
            return ok

        return check

    def _unconfirmed(self, command: Command) -> None:
        """The robot may or may not have taken ``command``: what it changes is not
        known any more."""
        self.stats.unconfirmed += 1
        linear, angular = self._targets(command)
        self._setpoint = (
            self._setpoint[0] if linear is None else None,
            self._setpoint[1] if angular is None else None,
        )

    async def _command(self, command: Command, packets: list[bytes], within: float) -> None:
        if self.link is not LinkState.UP or self._seen is None:
            raise RobotError(f"pioneer link {self.link} ({self._why}): {command.name} not sent")
        check = self._check_for(command, self._seen)
        future: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        entry = (check, future)
        self._checks.append(entry)
        if command.name is CommandName.RESET:
            self._resetting = True
        self._send(packets)
        self.stats.commands += 1
        try:
            async with asyncio.timeout(within):
                await future
        except TimeoutError:
            self._unconfirmed(command)
            raise RobotError(
                f"{command.name}: no SIP reflected it within {within:g} s (not sent again)"
            ) from None
        except RobotError:
            self._unconfirmed(command)
            raise
        finally:
            self._checks.remove(entry)
            if command.name is CommandName.RESET:
                self._resetting = False
        self.stats.confirmed += 1
        linear, angular = self._targets(command)
        self._setpoint = (
            self._setpoint[0] if linear is None else linear,
            self._setpoint[1] if angular is None else angular,
        )

    async def execute(self, command: Command) -> None:
        if command.is_motion or command.name is CommandName.STOP:
            self._turn = None
        start = self._seen.pose.heading if self._seen is not None else 0.0
        await self._command(command, self._packets_for(command), self.confirm_timeout)
        if command.name in (CommandName.TURN_LEFT, CommandName.TURN_RIGHT):
            assert command.angle is not None
            sign = 1 if command.name is CommandName.TURN_LEFT else -1
            self._turn = (start + sign * math.radians(max(1, round(command.angle))), False)

    async def stop(self) -> None:
        """ESTOP (at once, overriding the deceleration), then VEL 0 and RVEL 0 so
        nothing resumes.  With the link down this returns without raising: the
        firmware's watchdog has stopped the robot in the silence."""
        self._turn = None
        packets = [
            encode_command(Op.ESTOP),
            encode_command(Op.VEL, 0),
            encode_command(Op.RVEL, 0),
        ]
        try:
            await self._command(Command.stop(), packets, self.stop_confirm_timeout)
        except RobotError:
            if self.link is LinkState.UP:
                raise
            log.debug("pioneer %s: stop, link %s: the watchdog stops it", self.port, self.link)

    # ---- readings -----------------------------------------------------------------

    def _motion(self, seen: _Seen) -> Motion:
        if self._turn is not None:
            return Motion.ROTATING
        if seen.linear > STILL:
            return Motion.FORWARD
        if seen.linear < -STILL:
            return Motion.BACKWARD
        return Motion.ROTATING if abs(seen.angular) > STILL else Motion.STOPPED

    async def read_state(self) -> RobotState:
        """The newest SIP's state; while the link is not up, the robot treated as
        stopped at its last known pose, stamped now."""
        seen = self._seen
        if self.link is LinkState.UP and seen is not None:
            return RobotState(
                time=seen.time,
                pose=seen.pose,
                linear=seen.linear,
                angular=seen.angular,
                motion=self._motion(seen),
            )
        if self.link is LinkState.CLOSED:
            raise RobotError(f"pioneer {self.port}: driver closed")
        return RobotState(
            time=asyncio.get_running_loop().time(),
            pose=self.odometry.pose,
            linear=0.0,
            angular=0.0,
            motion=Motion.STOPPED,
        )

    async def read_sonars(self) -> SonarScan:
        """The sonar table after the next SIP that carries sonar readings (each
        sonar's newest range and when it came)."""
        seq = self._sonar_seq
        try:
            async with asyncio.timeout(self.sip_timeout):
                while self._sonar_seq == seq:
                    if self.link is not LinkState.UP:
                        raise RobotError(f"pioneer link {self.link} ({self._why}): no sonars")
                    await self._changed.wait()
        except TimeoutError:
            raise RobotError(
                f"pioneer {self.port}: no sonar reading for {self.sip_timeout:g} s"
            ) from None
        seen = self._seen
        assert seen is not None
        times = tuple(t if t else seen.time for t in self._fired)
        return SonarScan(time=seen.time, ranges=tuple(self._ranges), times=times, pose=seen.pose)

    async def read_infrared(self) -> InfraredScan:
        """A Pioneer has no infrared sensors: always an empty scan."""
        return InfraredScan(time=asyncio.get_running_loop().time(), ranges=())

    async def read_bumpers(self) -> BumperState:
        seen = self._seen
        if self.link is not LinkState.UP or seen is None:
            raise RobotError(f"pioneer link {self.link} ({self._why}): no bumpers")
        bars = {True: seen.sip.front_bumpers, False: seen.sip.rear_bumpers}
        pressed = tuple(bool(bars[front] >> bit & 1) for front, bit in self._bumpers)
        return BumperState(time=seen.time, pressed=pressed)

    # ---- lifetime -----------------------------------------------------------------

    async def _close_link(self) -> None:
        """CLOSE (after the STOP of leaving), then close the port."""
        self._send(self.connection.close())
        transport, self._transport = self._transport, None
        if transport is not None:
            await asyncio.sleep(0.05)  # let STOP and CLOSE leave
            transport.close()
        self._set_link(LinkState.CLOSED, "closed")


def _reflects(now: float, then: float, goal: float, old: float | None, tolerance: float) -> bool:
    """Whether a speed ``now`` (``then`` before the command) shows the robot set to
    ``goal`` rather than still to ``old`` (``None``: not known): there, or on its
    way there in a way the old set point does not explain."""
    if abs(now - goal) <= tolerance:
        return True
    if old is None:
        return (now - then) * (goal - then) > 0 and abs(now - then) > tolerance / 4
    if abs(goal - old) <= tolerance:
        return True  # nothing new to see: the same set point
    to_goal, to_old = goal - then, old - then
    if abs(to_old) <= tolerance or to_goal * to_old < 0:
        # The old set point held the speed, or pulled it the other way.
        return (now - then) * to_goal > 0 and abs(now - then) > tolerance / 4
    if abs(to_goal) > abs(to_old):
        # Both ahead, the goal farther: only passing the old set point shows it.
        return (now - old) * to_goal > 0 and abs(now - old) > tolerance
    return False  # the goal short of the old set point: only arriving shows it


def _angle(a: float) -> float:
    """``a`` in (-π, π]."""
    return math.atan2(math.sin(a), math.cos(a))
