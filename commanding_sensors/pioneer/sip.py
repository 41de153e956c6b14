"""The standard SIP (server information packet) and what a host makes of it:
the robot's parameters (conversion factors), the packet's fields, and the
odometry with the firmware's wrap-around taken out.  Sans-I/O.

A standard SIP has type ``0x32`` (stopped) or ``0x33`` (moving); its fields are
little-endian, in this order (``docs/pioneer.md``, "SIP")::

    XPOS u16 (low 15 bits)  YPOS u16 (low 15 bits)  THPOS i16
    L VEL i16  R VEL i16  BATTERY u8  STALL/BUMPERS u16  CONTROL i16  FLAGS u16
    COMPASS u8  SONAR COUNT u8  (SONAR NUMBER u8, RANGE u16) x COUNT
    GRIP_STATE ANPORT ANALOG DIGIN DIGOUT (5 x u8)
    optional: BATTERY x10 u16, CHARGE STATE u8, ROTATIONAL VELOCITY i16 (x10 deg/s)
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pydantic import BaseModel, ConfigDict, Field

from ..description import ArcBumper, RobotDescription, SegmentBumper
from ..robot import Pose

__all__ = [
    "P3DX",
    "ArcosParams",
    "Odometry",
    "Sip",
    "bumper_bits",
    "decode_sip",
    "velocities",
]

SIP_STOPPED = 0x32
SIP_MOVING = 0x33
SIP_TYPES = frozenset({SIP_STOPPED, SIP_MOVING})

_HEAD = struct.Struct("<HHhhhBHhHBB")
"""XPOS .. SONAR COUNT."""
_READING = struct.Struct("<BH")
_TAIL = struct.Struct("<HBh")
"""The optional fields after the I/O bytes: battery x10, charge state, rotational
velocity x10."""
IO_BYTES = 5
POSITION_MODULO = 0x8000
"""XPOS and YPOS count modulo this (their low 15 bits)."""
HEADING_MODULO = 4096
"""THPOS units in a whole turn (with ``AngleConvFactor`` 2π/4096)."""


class ArcosParams(BaseModel):
    """What a host needs to know of one robot model to read its SIPs and command it
    (ARIA's parameter file; the defaults are the P3-DX's, ``params/p3dx.p``).

    Conversion factors as ARIA names them: ``angle_conv`` rad per heading unit,
    ``dist_conv`` mm per position unit, ``vel_conv`` mm/s per velocity unit,
    ``range_conv`` mm per sonar unit, ``diff_conv`` (rad/s) per (mm/s) of half the
    wheels' difference; ``max_speed_mm`` and ``max_rotation_deg`` the firmware's
    absolute maxima.  The robot's geometry and operating limits are its
    :class:`~commanding_sensors.description.RobotDescription`'s.  ``no_echo_mm``:
    a sonar range at or beyond this is *no echo* (``inf``), this library's
    convention for the emulator's ranges.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    name: str = "p3dx"
    angle_conv: float = Field(2 * math.pi / HEADING_MODULO, gt=0)
    dist_conv: float = Field(0.485, gt=0)
    vel_conv: float = Field(1.0, gt=0)
    range_conv: float = Field(1.0, gt=0)
    diff_conv: float = Field(0.0056, gt=0)
    vel2_divisor: float = Field(20.0, gt=0)
    max_speed_mm: int = Field(2200, gt=0)
    max_rotation_deg: int = Field(500, gt=0)
    no_echo_mm: int = Field(5000, gt=0, le=0xFFFF)


P3DX = ArcosParams()


@dataclass(frozen=True, slots=True)
class Sip:
    """One standard SIP's fields, in wire units (see the module's docstring)."""

    moving: bool
    x: int
    y: int
    heading: int
    left: int
    right: int
    battery: int
    stall_bumpers: int
    control: int
    flags: int
    compass: int
    sonars: tuple[tuple[int, int], ...]
    """``(sonar number, range)`` of each reading this SIP carries."""
    rotation: int | None = None
    """Rotational velocity x10 deg/s, when the firmware sends it."""

    @property
    def left_stall(self) -> bool:
        return bool(self.stall_bumpers & 0x0001)

    @property
    def right_stall(self) -> bool:
        return bool(self.stall_bumpers & 0x0100)

    @property
    def rear_bumpers(self) -> int:
        """Bits 0.. of the rear bumper bar (the low byte's bits 1-7)."""
        return (self.stall_bumpers >> 1) & 0x7F

    @property
    def front_bumpers(self) -> int:
        """Bits 0.. of the front bumper bar (the high byte's bits 1-7)."""
        return (self.stall_bumpers >> 9) & 0x7F

    @property
    def motors_enabled(self) -> bool:
        return bool(self.flags & 0x0001)

    @property
    def sonar_arrays(self) -> int:
        """Bits of the sonar arrays enabled (FLAGS bits 1-4)."""
        return (self.flags >> 1) & 0x0F


def decode_sip(packet_type: int, data: bytes) -> Sip | None:
    """The SIP in a packet of ``packet_type`` with body ``data`` (after the type
    byte), or ``None`` if it is no standard SIP or is shorter than its fields say.
    Never raises."""
    if packet_type not in SIP_TYPES or len(data) < _HEAD.size:
        return None
    x, y, th, left, right, battery, sb, control, flags, compass, count = _HEAD.unpack_from(data)
    at = _HEAD.size
    if len(data) < at + count * _READING.size:
        return None
    readings = tuple(_READING.unpack_from(data, at + i * _READING.size) for i in range(count))
    at += count * _READING.size + IO_BYTES
    rotation = None
    if len(data) >= at + _TAIL.size:
        rotation = _TAIL.unpack_from(data, at)[2]
    return Sip(
        moving=packet_type == SIP_MOVING,
        x=x & 0x7FFF,
        y=y & 0x7FFF,
        heading=th,
        left=left,
        right=right,
        battery=battery,
        stall_bumpers=sb,
        control=control,
        flags=flags,
        compass=compass,
        sonars=readings,
        rotation=rotation,
    )


def _nearest(delta: int, modulo: int) -> int:
    """``delta`` taken modulo ``modulo``, as the step of least magnitude."""
    return (delta + modulo // 2) % modulo - modulo // 2


class Odometry:
    """The robot's pose from its SIPs, in metres and radians, unwrapped.

    The firmware counts XPOS and YPOS in 15 bits and THPOS in a turn of 4096 units;
    each SIP's change is taken as the shortest step modulo those, so the pose goes on
    across the wrap.  The first SIP after :meth:`rebase` is where the pose is
    ``at`` (the origin at first; the last known pose after a reconnection, so a
    link outage does not move the robot; the origin again after ``SETO``).
    """

    def __init__(self, params: ArcosParams = P3DX) -> None:
        self.params = params
        self._raw: tuple[int, int, int] | None = None
        self._total = (0, 0, 0)
        """Unwrapped raw position and heading since the last rebase."""
        self._at = Pose(0.0, 0.0, 0.0)
        self._first_heading = 0
        self.pose = Pose(0.0, 0.0, 0.0)

    def rebase(self, at: Pose | None = None) -> None:
        """Let the next SIP be where the pose is ``at`` (default: where it is now)."""
        self._raw = None
        self._total = (0, 0, 0)
        self._at = self.pose if at is None else at

    def update(self, sip: Sip) -> Pose:
        """The pose after ``sip``."""
        raw = (sip.x, sip.y, sip.heading)
        if self._raw is not None:
            dx = _nearest(raw[0] - self._raw[0], POSITION_MODULO)
            dy = _nearest(raw[1] - self._raw[1], POSITION_MODULO)
            dh = _nearest(raw[2] - self._raw[2], HEADING_MODULO)
            tx, ty, th = self._total
            self._total = (tx + dx, ty + dy, th + dh)
            first_heading = self._first_heading
        else:
            self._first_heading = first_heading = raw[2]
        self._raw = raw
        p = self.params
        # The firmware's own frame, turned so that the first SIP's heading is ours.
        ux, uy = self._total[0] * p.dist_conv / 1000, self._total[1] * p.dist_conv / 1000
        turn = self._at.heading - first_heading * p.angle_conv
        c, s = math.cos(turn), math.sin(turn)
        self.pose = Pose(
            self._at.x + c * ux - s * uy,
            self._at.y + s * ux + c * uy,
            self._at.heading + self._total[2] * p.angle_conv,
        )
        return self.pose


def velocities(sip: Sip, params: ArcosParams = P3DX) -> tuple[float, float]:
    """``(linear m/s, angular rad/s)`` of ``sip``: the wheels' mean, and the
    rotational velocity the firmware sends or else the wheels' difference."""
    left, right = sip.left * params.vel_conv, sip.right * params.vel_conv
    linear = (left + right) / 2 / 1000
    if sip.rotation is not None:
        return linear, math.radians(sip.rotation / 10)
    return linear, (right - left) / 2 * params.diff_conv


def bumper_bits(description: RobotDescription) -> tuple[tuple[bool, int], ...]:
    """Where each of ``description``'s bumpers is in a SIP: ``(front, bit)``, the
    bit of the front (``True``) or rear bar.  A bumper named ``front-K`` or
    ``rear-K`` is bit ``K - 1`` of its bar (K = 1 at the robot's left, as the
    shipped ``p3dx`` names them); others are numbered in their order, those ahead
    of the centre on the front bar."""
    out: list[tuple[bool, int]] = []
    counts = {True: 0, False: 0}
    for bumper in description.bumpers:
        bar, _, number = bumper.name.partition("-")
        if bar in ("front", "rear") and number.isdigit() and 1 <= int(number) <= 7:
            out.append((bar == "front", int(number) - 1))
            continue
        front = _ahead(bumper)
        out.append((front, counts[front]))
        counts[front] += 1
    return tuple(out)


def _ahead(bumper: SegmentBumper | ArcBumper) -> bool:
    if isinstance(bumper, SegmentBumper):
        return bumper.a[0] + bumper.b[0] > 0
    return math.cos(math.radians((bumper.from_deg + bumper.to_deg) / 2)) > 0
