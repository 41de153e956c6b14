"""The driver: a :class:`~commanding_sensors.Robot` over a Create 2's Open Interface.

``async with Create2Robot("/dev/ttyUSB0") as robot:`` opens the port at 115200 baud
(any pyserial URL, or a :class:`~commanding_sensors.serial.PseudoTerminal`), sends
Start (128) and Safe (131) (Full, 132, only with ``full=True``, and a warning: Full
mode does not stop at a cliff), asks for the sensor stream (148) and returns once
the first intact frame shows the OI in the mode asked for.  Leaving the block stops
the wheels, pauses the stream and sends Start, which puts the OI back in Passive
(motors off), then closes the port.

**Motion** is Drive Direct (145) only: ``GO-FRWD``/``GO-BKWD`` both wheels at the
speed, ``VELOCITY`` the wheel speeds of ``(linear, angular)`` (scaled down together
when a wheel would pass 500 mm/s, so the curvature holds), ``TURN-LEFT``/``-RIGHT``
a spin in place at ``turn_rate`` that the stream's encoder counts end once the
angle is turned (or, failing the counts, after the time it should take plus a
margin), then the translation before it resumes, as the simulated LABMATE does.
``STOP`` zeroes both wheels; ``RESET`` zeroes the odometry and, after a fall back
to Passive, enters Safe mode again.

**Sensors** come from the stream, every 15 ms (:data:`STREAM_IDS`): bumps and wheel
drops (7), the four cliffs (9-12, :meth:`~Create2Robot.read_cliffs`), the OI mode
(35), the encoder counts (43, 44) and the light bumper (45, 46-51).  Distance and
angle (19, 20) are *not* used: firmware before 3.3.0 reports them wrongly, and the
encoders give both.  Every
``read_*`` answers at once from the newest frame, so no call waits on the wire.

**Emergencies.**  In Safe mode the OI itself drops to Passive (and stops the
motors) on a cliff or a wheel drop.  The driver sees the mode change in the
stream, logs it as an emergency, calls ``on_emergency`` and refuses every motion
command (:class:`RobotError`) until a ``RESET``.

**No watchdog in the OI**: a Create 2 left with its wheels turning drives on.  So
the driver stops it itself: when it is closed; when the stream stops coming for
``stream_timeout`` (the link is then *down*: motion refused, a stop and Start sent
blindly, and Start, Safe and Stream sent again every ``retry`` until frames come
back); and by a **host deadman**: ``deadman`` seconds (0.5) without an
``execute`` while an open-ended motion (``GO-*``, ``VELOCITY``) runs, whatever
the server's own deadman is set to.  A turn ends itself.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Self

from ..commands import Command, CommandName
from ..description import RobotDescription, load_description
from ..lifetime import reap
from ..robot import (
    BumperState,
    CliffState,
    InfraredScan,
    LinkState,
    Motion,
    Pose,
    RobotError,
    RobotState,
    SonarScan,
)
from ..serial.link import Link, PseudoTerminal, try_open_link
from . import oi
from .light import LightBumpModel
from .oi import Hazards, Mode, Opcode, Packet

log = logging.getLogger(__name__)

STREAM_IDS: tuple[int, ...] = (
    Packet.BUMPS_WHEEL_DROPS,
    *oi.CLIFFS,
    Packet.OI_MODE,
    Packet.LEFT_ENCODER,
    Packet.RIGHT_ENCODER,
    Packet.LIGHT_BUMPER,
    *oi.LIGHT_BUMP_SIGNALS,
)
"""The packets streamed: 15 ids, a 41-byte frame every 15 ms (172 bytes fit)."""


CLOSE_GRACE = 0.05
"""s closing waits for the last bytes (the stop, Start) to leave."""
SPEED_WINDOW = 0.06
"""s of frames the measured speeds average over (four frames)."""


@dataclass
class _Turn:
    direction: float
    """+1 left (counter-clockwise), -1 right."""
    angle: float
    """rad to turn, as the odometry measures it."""
    last_heading: float
    turned: float
    """rad turned so far, summed frame by frame (so a full turn adds up)."""
    deadline: float
    resume: float
    """m/s of translation to resume afterwards."""


class Create2Robot:
    """Implements :class:`~commanding_sensors.Robot` over a Create 2's serial OI.

    ``url``: a pyserial URL or device path, or a :class:`PseudoTerminal`.
    ``full``: Full mode instead of Safe (no stop at cliffs and wheel drops).
    ``deadman``: seconds without an ``execute`` after which an open-ended motion
    is stopped (``None``: never; not advised, the OI has no watchdog).
    ``stream_timeout``: seconds without an intact frame after which the link is
    down.  ``retry``: seconds between attempts to bring it back.
    ``connect_timeout``: how long entering waits for the first frame.
    ``description``: the robot's (default: the shipped ``create2``): its limits,
    wheel base, ``turn_rate`` (rad/s of ``TURN-*``) and ``angular_accel`` (the
    braking of a spin: the stop is sent early by the angle that takes).
    ``light``: the light bumper's signal to range model.  ``on_emergency`` is
    called with the reason when Safe mode falls back to Passive.
    """

    def __init__(
        self,
        url: str | PseudoTerminal,
        baudrate: int = oi.BAUDRATE,
        *,
        full: bool = False,
        deadman: float | None = 0.5,
        stream_timeout: float = 0.5,
        retry: float = 0.5,
        connect_timeout: float = 5.0,
        description: RobotDescription | None = None,
        light: LightBumpModel | None = None,
        on_emergency: Callable[[str], None] | None = None,
        **serial_options: Any,
    ) -> None:
        self.url = url
        self.baudrate = baudrate
        self.full = full
        self.deadman = deadman
        self.stream_timeout = stream_timeout
        self.retry = retry
        self.connect_timeout = connect_timeout
        self.description = description or load_description("create2")
        limits = self.description.limits
        self.turn_rate = limits.turn_rate
        self.turn_braking = limits.angular_accel
        self.wheel_base = self.description.drive.wheel_base
        self.light = light or LightBumpModel()
        self.limits = self.description.robot_limits()
        self.on_emergency = on_emergency
        self.serial_options = serial_options
        self.decoder = oi.StreamDecoder(STREAM_IDS)
        self.odometry = oi.EncoderOdometry(wheel_base=self.wheel_base)
        self.link = LinkState.CLOSED
        self.mode: Mode | None = None
        """The OI mode the newest frame reports."""
        self.hazards = Hazards()
        self.emergency: str | None = None
        """Why Safe mode fell back to Passive, until a ``RESET``; ``None`` otherwise."""
        self.deadman_stops = 0
        self.link_losses = 0
        self._values: dict[int, int] = {}
        self._frame_at = -math.inf
        self._port: Link | None = None
        self._keeper: asyncio.Task[None] | None = None
        self._changed = asyncio.Event()
        self._wheels = (0, 0)
        """(right, left) mm/s last sent."""
        self._linear = 0.0
        """m/s of the open-ended motion commanded (what a turn resumes)."""
        self._angular = 0.0
        self._turn: _Turn | None = None
        self._commanded_at = -math.inf
        self._speeds = (0.0, 0.0)
        """(linear, angular) measured by the encoders."""
        self._travel: deque[tuple[float, float, float]] = deque(maxlen=64)
        """(time, left m, right m) of recent frames, for the speeds."""
        self._asked_at = -math.inf

    @property
    def _wanted(self) -> Mode:
        return Mode.FULL if self.full else Mode.SAFE

    def _now(self) -> float:
        return asyncio.get_running_loop().time()

    # ---- the wire ------------------------------------------------------------------

    def _send(self, data: bytes) -> None:
        port = self._port
        if port is not None:
            port.write(data)

    def _wheels_to(self, right: int, left: int) -> None:
        self._wheels = (right, left)
        self._send(oi.drive_direct(right, left))

    def _handshake(self, stream: bool = True) -> None:
        """Start (only while the OI is not known to be started: Start in Safe mode
        would drop it to Passive), the mode asked for, and (``stream``) the stream
        request: also what brings a link back.  At most once every ``retry``."""
        now = self._now()
        if now - self._asked_at < self.retry:
            return
        self._asked_at = now
        start = bytes([Opcode.START]) if self.mode in (None, Mode.OFF) else b""
        self._send(start + bytes([Opcode.FULL if self.full else Opcode.SAFE]))
        if stream:
            self._send(oi.stream_request(STREAM_IDS))

    def _on_data(self, data: bytes) -> None:
        if self.link is LinkState.CLOSED:
            return
        now = self._now()
        for frame in self.decoder.feed(data):
            self._on_frame(frame.values, now)

    def _on_frame(self, values: dict[int, int], now: float) -> None:
        self._values = values
        self._frame_at = now
        left, right = self.odometry.update(
            values[Packet.LEFT_ENCODER], values[Packet.RIGHT_ENCODER]
        )
        self._note_travel(now, left, right)
        self.hazards = Hazards.of(values)
        mode = Mode(values[Packet.OI_MODE]) if values[Packet.OI_MODE] <= 3 else None
        previous, self.mode = self.mode, mode
        if previous is self._wanted and mode is Mode.PASSIVE and self.emergency is None:
            self._fell_back()
        if self._turn is not None:
            self._follow_turn(now)
        if self.link is not LinkState.UP and mode is self._wanted:
            self._set_link(LinkState.UP)
        elif self.link is LinkState.UP and mode is not self._wanted and self.emergency is None:
            # not in the mode asked for yet, or changed by someone else: ask again
            self._handshake(stream=False)

    def _note_travel(self, now: float, left: float, right: float) -> None:
        """The speeds over the last ``SPEED_WINDOW`` of frames: frames that arrive
        together (a pty or USB adapter delivers them in bunches) make no spike."""
        window = self._travel
        total = window[-1][1:] if window else (0.0, 0.0)
        window.append((now, total[0] + left, total[1] + right))
        while len(window) > 2 and now - window[1][0] >= SPEED_WINDOW:
            window.popleft()
        t0, l0, r0 = window[0]
        if now - t0 > 0:
            dl, dr = (window[-1][1] - l0) / (now - t0), (window[-1][2] - r0) / (now - t0)
            self._speeds = ((dl + dr) / 2, (dr - dl) / self.wheel_base)

    def _fell_back(self) -> None:
        why = self.hazards.why() or "the charger or an unknown hazard"
        self.emergency = f"Safe mode fell back to Passive ({why})"
        self._turn = None
        self._linear = self._angular = 0.0
        self._wheels = (0, 0)
        log.error("create2 %s: EMERGENCY: %s; motion refused until RESET", self.url, self.emergency)
        if self.on_emergency is not None:
            self.on_emergency(self.emergency)

    def _on_lost(self, exc: Exception | None) -> None:
        self._port = None
        if self.link is LinkState.CLOSED or self._keeper is None:
            return  # closed on purpose
        self._set_link(LinkState.DOWN, f"port lost: {exc}" if exc else "port closed")

    def _set_link(self, state: LinkState, why: str = "") -> None:
        if state is self.link:
            return
        self.link = state
        level = logging.WARNING if state is LinkState.DOWN else logging.INFO
        log.log(level, "create2 %s: link %s%s", self.url, state, f" ({why})" if why else "")
        if state is LinkState.DOWN:
            self.link_losses += 1
            self.mode = None  # unknown: the robot may have been reset or turned off
            self.odometry.rebase()  # nor what the counters did in the gap
            self._halt()
        self._changed.set()
        self._changed = asyncio.Event()

    # ---- the keeper: the link, the deadman, the turn's timer ----------------------

    async def _keep(self) -> None:
        """Opens the port, handshakes, watches the stream's freshness and the
        deadman, and after a link loss tries again every ``retry``."""
        while True:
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
                    await asyncio.sleep(self.retry)
                    continue
                self._asked_at = -math.inf
                self._handshake()
            now = self._now()
            if self.link is LinkState.UP and now - self._frame_at > self.stream_timeout:
                self._set_link(LinkState.DOWN, f"no stream frame for {self.stream_timeout:g} s")
            if self.link is not LinkState.UP:
                self._handshake()
            self._check_deadman(now)
            if self._turn is not None:
                self._follow_turn(now)
            await asyncio.sleep(min(self.retry, self.stream_timeout / 2, 0.05))

    def _check_deadman(self, now: float) -> None:
        if self.deadman is None or self._turn is not None or self._wheels == (0, 0):
            return
        if now - self._commanded_at > self.deadman:
            self.deadman_stops += 1
            log.warning(
                "create2 %s: host deadman: no command for %.2f s while moving; stopped",
                self.url,
                now - self._commanded_at,
            )
            self._halt()

    def _halt(self) -> None:
        """Both wheels to zero and nothing to resume."""
        self._turn = None
        self._linear = self._angular = 0.0
        self._wheels_to(0, 0)

    def _follow_turn(self, now: float) -> None:
        turn = self._turn
        assert turn is not None
        heading = self.odometry.pose.heading
        turn.turned += turn.direction * math.remainder(heading - turn.last_heading, math.tau)
        turn.last_heading = heading
        done = turn.turned >= turn.angle - self._stopping_angle()
        if not done and now < turn.deadline:
            return
        if not done:
            log.warning(
                "create2 %s: turn ended by its timer, %.1f of %.1f degrees measured",
                self.url,
                math.degrees(turn.turned),
                math.degrees(turn.angle),
            )
        self._turn = None
        self._linear = turn.resume
        self._commanded_at = now  # the resumed motion's deadman starts now
        self._wheels_to(*oi.wheel_speeds(turn.resume, 0.0))

    def _stopping_angle(self) -> float:
        """The angle the spin goes on turning after the stop is sent, so it is sent
        that much early: half a frame period at the measured rate, and the braking
        angle at ``turn_braking``."""
        rate = abs(self._speeds[1])
        return rate * oi.STREAM_PERIOD / 2 + rate**2 / (2 * self.turn_braking)

    # ---- Robot ---------------------------------------------------------------------

    def _require_motion(self, command: Command) -> None:
        if self.emergency is not None:
            raise RobotError(f"{command.name} refused: {self.emergency}; RESET first")
        if self.link is not LinkState.UP:
            raise RobotError(f"{command.name} not sent: create2 link {self.link}")

    async def execute(self, command: Command) -> None:
        now = self._now()
        self._commanded_at = now
        name = command.name
        if name is CommandName.RESET:
            self.odometry.pose = Pose(0.0, 0.0, 0.0)
            if self.emergency is not None:
                log.warning(
                    "create2 %s: RESET after the emergency: %s mode again",
                    self.url,
                    self._wanted.name,
                )
                self.emergency = None
                self._asked_at = -math.inf
                self._handshake(stream=False)
            return
        if name is CommandName.STOP:
            self._halt()
            return
        self._require_motion(command)
        if name in (CommandName.GO_FRWD, CommandName.GO_BKWD):
            assert command.speed is not None
            speed = min(command.speed, self.limits.max_speed)
            self._turn = None
            self._linear = speed if name is CommandName.GO_FRWD else -speed
            self._angular = 0.0
            self._wheels_to(*oi.wheel_speeds(self._linear, 0.0))
        elif name is CommandName.VELOCITY:
            assert command.linear is not None and command.angular is not None
            self._turn = None
            self._linear, self._angular = command.linear, command.angular
            self._wheels_to(*oi.wheel_speeds(command.linear, command.angular, self.wheel_base))
        else:
            assert command.angle is not None
            direction = 1.0 if name is CommandName.TURN_LEFT else -1.0
            angle = math.radians(command.angle)
            resume = self._turn.resume if self._turn is not None else self._linear
            self._turn = _Turn(
                direction=direction,
                angle=angle,
                last_heading=self.odometry.pose.heading,
                turned=0.0,
                deadline=now + 1.5 * angle / self.turn_rate + 0.5,
                resume=resume,
            )
            self._wheels_to(*oi.wheel_speeds(0.0, direction * self.turn_rate, self.wheel_base))

    async def stop(self) -> None:
        """Both wheels to zero; never raises (with the link down the stop is sent
        anyway: the wire may work one way)."""
        self._halt()

    def _stale(self) -> bool:
        return self._now() - self._frame_at > self.stream_timeout

    def _motion(self) -> Motion:
        if self._turn is not None or (self._linear == 0 and self._angular != 0):
            return Motion.ROTATING
        if self._linear > 0:
            return Motion.FORWARD
        if self._linear < 0:
            return Motion.BACKWARD
        linear, angular = self._speeds
        if abs(linear) > 1e-3:
            return Motion.FORWARD if linear > 0 else Motion.BACKWARD
        return Motion.ROTATING if abs(angular) > 1e-2 else Motion.STOPPED

    async def read_state(self) -> RobotState:
        """The encoder odometry and speeds of the newest frame; with the link down,
        the last pose, stopped, stamped now (the driver has sent the stop)."""
        if self.link is LinkState.CLOSED:
            raise RobotError(f"create2 {self.url}: driver closed")
        if self.link is not LinkState.UP or self._stale():
            return RobotState(
                time=self._now(), pose=self.odometry.pose, linear=0.0, angular=0.0,
                motion=Motion.STOPPED,
            )  # fmt: skip
        linear, angular = self._speeds
        return RobotState(
            time=self._frame_at,
            pose=self.odometry.pose,
            linear=linear,
            angular=angular,
            motion=self._motion(),
        )

    def _fresh(self, what: str) -> dict[int, int]:
        if self.link is not LinkState.UP or self._stale():
            raise RobotError(f"create2 {self.url}: no fresh {what} (link {self.link})")
        return self._values

    async def read_sonars(self) -> SonarScan:
        """The Create 2 has no sonar ring: an empty scan of the newest frame."""
        self._fresh("stream frame")
        return SonarScan(time=self._frame_at, ranges=(), times=(), pose=self.odometry.pose)

    async def read_infrared(self) -> InfraredScan:
        """The six light bumpers, left to right, as ranges (m, ``inf``: nothing
        seen) through the light bump model."""
        values = self._fresh("light bumper")
        ranges = tuple(self.light.range_of(values[i]) for i in oi.LIGHT_BUMP_SIGNALS)
        return InfraredScan(time=self._frame_at, ranges=ranges)

    async def read_bumpers(self) -> BumperState:
        """(left, right)."""
        self._fresh("bumper")
        return BumperState(time=self._frame_at, pressed=self.hazards.bumps)

    @property
    def cliff_count(self) -> int:
        """The four cliff sensors (packets 9-12)."""
        return len(oi.CLIFFS)

    async def read_cliffs(self) -> CliffState:
        """(left, front left, front right, right): the description's cliff sensors'
        order.  In Safe mode a cliff also drops the OI to Passive (see
        *Emergencies*); in Full mode this is all that reports it."""
        self._fresh("cliff")
        return CliffState(time=self._frame_at, seen=self.hazards.cliffs)

    # ---- lifetime ------------------------------------------------------------------

    async def __aenter__(self) -> Self:
        if self.full:
            log.warning(
                "create2 %s: FULL mode: the robot will NOT stop at cliffs, wheel drops or "
                "the charger; only the host can stop it",
                self.url,
            )
        self._set_link(LinkState.CONNECTING)
        self._keeper = asyncio.get_running_loop().create_task(self._keep(), name="create2-link")
        try:
            async with asyncio.timeout(self.connect_timeout):
                while self.link is not LinkState.UP:
                    await self._changed.wait()
        except TimeoutError:
            await self.aclose()
            raise RobotError(
                f"create2 {self.url}: no stream frame in {self.wanted_mode_name()} mode "
                f"within {self.connect_timeout:g} s"
            ) from None
        return self

    def wanted_mode_name(self) -> str:
        return self._wanted.name.capitalize()

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        """Stop the wheels, pause the stream, Start (Passive: motors off), end the
        keeper, close the port.  Frames that still arrive are ignored (the Start
        that ends the session is no fall back)."""
        self._set_link(LinkState.CLOSED)
        self._halt()
        self._send(bytes([Opcode.PAUSE_RESUME_STREAM, 0, Opcode.START]))
        if self._keeper is not None:
            await reap(self._keeper, "create2: the link task")
            self._keeper = None
        port, self._port = self._port, None
        if port is not None:
            await asyncio.sleep(CLOSE_GRACE)  # the last bytes written before the port closes
            port.close()
