"""The message set: what each frame's type and payload mean (the LABMATE vocabulary).

This layer knows nothing about start markers or checksums (that is
:mod:`.framing`); it turns a message object into ``(type, payload)`` and back.
A user whose robot has another manual writes another :class:`MessageSet` over the
same message classes and keeps the framing, or keeps this one and swaps the framing.

Requests go from the driver to the robot, replies come back with the request's
sequence number.  Numbers on the wire are big-endian integers in fixed units:

========================  =================================================
quantity                  wire unit
========================  =================================================
distance, range           micrometres (pose), millimetres (sonar, infrared)
speed                     micrometres per second
angle (heading)           microradians; turn angles in microdegrees
angular speed             microradians per second
age of a reading          milliseconds before the reply was encoded
========================  =================================================

A range of ``0xFFFF`` is *no echo* (``math.inf``).  Decoding raises
:class:`ProtocolError` (and only that) for a payload it cannot accept.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum, StrEnum
from typing import Protocol

from pydantic import ValidationError

from ..commands import Command, CommandName
from ..errors import CommandingSensorsError
from ..robot import Motion, Pose, RobotLimits

VERSION = 3
"""The message set's version, exchanged in ``HELLO`` / ``WELCOME`` (2: ``HELLO``
carries the driver's session id; ``ERROR TOO_OLD``; 3: ``WELCOME`` may name the
world an emulator serves, with its digest)."""

WORLD_DIGEST_SIZE = 8
"""bytes of a world's digest in ``WELCOME``"""


class ProtocolError(CommandingSensorsError):
    """A peer sent something this message set cannot accept; the message says what."""


class UnknownType(ProtocolError):
    """The frame's type is not in the message set."""


class MessageType(IntEnum):
    """The ``TYPE`` byte of each frame."""

    HELLO = 0x01
    PING = 0x02
    RESET = 0x10
    STOP = 0x11
    GO_FRWD = 0x12
    GO_BKWD = 0x13
    TURN_LEFT = 0x14
    TURN_RIGHT = 0x15
    VELOCITY = 0x16
    READ_STATUS = 0x20
    READ_SONARS = 0x21
    READ_IR = 0x22
    READ_BUMPERS = 0x23
    ACK = 0x80
    WELCOME = 0x81
    STATUS = 0xA0
    SONARS = 0xA1
    INFRARED = 0xA2
    BUMPERS = 0xA3
    ERROR = 0xFF


class ErrorCode(IntEnum):
    """Why the robot answered ``ERROR`` instead of doing what it was asked."""

    UNKNOWN_TYPE = 1
    """The request's type is not in the message set."""
    BAD_PAYLOAD = 2
    """The payload has the wrong length or a value out of range."""
    NOT_CONNECTED = 3
    """No ``HELLO`` since the robot's controller started: say hello first."""
    ROBOT_ERROR = 4
    """The low-level controller raised; the text is its message."""
    TOO_OLD = 5
    """The request's sequence number is behind the robot's window: not carried out."""


class Reading(StrEnum):
    """What a ``READ-*`` request asks for."""

    STATUS = "status"
    SONARS = "sonars"
    INFRARED = "infrared"
    BUMPERS = "bumpers"


# ---- requests -------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Hello:
    """Open a session, or come back to it: the robot stops and answers
    :class:`Welcome`.  ``session`` is the id the driver chose once (0 to 2**32 - 1);
    the robot forgets the sequence numbers it remembers only for another id."""

    version: int = VERSION
    session: int = 0


@dataclass(frozen=True, slots=True)
class Ping:
    """Keep the link alive (the robot's watchdog stops it after a silence); answered
    :class:`Ack`."""


@dataclass(frozen=True, slots=True)
class Execute:
    """Carry out one command; answered :class:`Ack` once the robot has taken it.
    The command's ``ttl`` is not sent: expiry is the server's business."""

    command: Command


@dataclass(frozen=True, slots=True)
class Read:
    """Ask for one reading; answered :class:`Status`, :class:`Sonars`,
    :class:`Infrared` or :class:`Bumpers`."""

    what: Reading


# ---- replies --------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Ack:
    """The request was carried out."""


@dataclass(frozen=True, slots=True)
class Welcome:
    """The answer to :class:`Hello`: the robot's version and sensor counts, and
    for an emulator the name of the world it serves (at most 64 bytes of UTF-8)
    and its digest (:data:`WORLD_DIGEST_SIZE` bytes); a real robot, in no world
    file, sends neither (``world`` empty, ``digest`` empty)."""

    version: int
    sonars: int
    infrared: int
    bumpers: int
    world: str = ""
    digest: bytes = b""


@dataclass(frozen=True, slots=True)
class Status:
    """Odometry and motion, ``age`` seconds old when sent."""

    age: float
    pose: Pose
    linear: float
    angular: float
    motion: Motion


@dataclass(frozen=True, slots=True)
class Sonars:
    """One ring firing: finished ``age`` seconds before sending; sonar ``i`` fired
    ``ages[i]`` seconds before sending and saw ``ranges[i]`` metres."""

    age: float
    pose: Pose
    ranges: tuple[float, ...]
    ages: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class Infrared:
    age: float
    ranges: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class Bumpers:
    age: float
    pressed: tuple[bool, ...]


@dataclass(frozen=True, slots=True)
class Error:
    """The request was not carried out, and why."""

    code: ErrorCode
    text: str = ""


Request = Hello | Ping | Execute | Read
Reply = Ack | Welcome | Status | Sonars | Infrared | Bumpers | Error
Message = Request | Reply


class MessageSet(Protocol):
    """Maps message objects to ``(type, payload)`` and back."""

    def encode(self, message: Message) -> tuple[int, bytes]: ...

    def decode(self, type_: int, payload: bytes) -> Message: ...


# ---- fixed-point helpers --------------------------------------------------

_I32 = (-(2**31), 2**31 - 1)
MICRO = 1e6
"""Fixed-point scale of every int32 quantity: micrometres, microradians, microdegrees."""
WIRE_MAX = _I32[1] / MICRO
"""The largest magnitude an int32 quantity carries: 2147.483647 (m/s, rad/s, degrees)."""
WIRE_MIN_TURN = 1 / MICRO
"""The smallest turn the wire tells from no turn: one microdegree."""
NO_ECHO = 0xFFFF
MAX_AGE_MS = 0xFFFF
MAX_TEXT = 200
"""Longest ``ERROR`` text in bytes (longer texts are cut)."""


def _fixed(value: float, name: str) -> int:
    """``value`` in micro-units as an int32; ``ValueError`` naming ``name`` and the
    value if it is not finite or beyond the int32's range."""
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value!r} cannot be sent")
    scaled = value * MICRO
    if not _I32[0] - 0.5 < scaled < _I32[1] + 0.5:  # also catches an infinite product
        raise ValueError(f"{name} = {value!r} is out of the wire's range (±{WIRE_MAX})")
    return round(scaled)


def _turn(angle: float) -> int:
    out = _fixed(angle, "angle")
    if out <= 0:
        raise ValueError(
            f"angle = {angle!r} degrees is below the wire's resolution ({WIRE_MIN_TURN:g}°)"
        )
    return out


def fit_to_wire(limits: RobotLimits) -> RobotLimits:
    """``limits`` narrowed to what this message set's encoding carries: speeds and
    turns at most :data:`WIRE_MAX`, turns at least :data:`WIRE_MIN_TURN`."""
    return limits.model_copy(
        update={
            "max_speed": min(limits.max_speed, WIRE_MAX),
            "max_angular": min(limits.max_angular, WIRE_MAX),
            "max_turn": min(limits.max_turn, WIRE_MAX),
            "min_turn": max(limits.min_turn, WIRE_MIN_TURN),
        }
    )


def _range_mm(value: float) -> int:
    if value == math.inf:
        return NO_ECHO
    if not value >= 0.0:  # also catches NaN
        raise ValueError(f"range {value!r} cannot be sent")
    return min(round(value * 1000.0), NO_ECHO - 1)


def _from_mm(value: int) -> float:
    return math.inf if value == NO_ECHO else value / 1000.0


def _age_ms(age: float) -> int:
    return max(0, min(MAX_AGE_MS, round(age * 1000.0))) if math.isfinite(age) else MAX_AGE_MS


_POSE = struct.Struct(">iii")
_AGE = struct.Struct(">H")
_PAIR = struct.Struct(">HH")
_U8 = struct.Struct(">B")
_HELLO = struct.Struct(">BI")
_SPEED = struct.Struct(">i")
_VELOCITY = struct.Struct(">ii")
_WELCOME = struct.Struct(">BBBB")
_STATUS = struct.Struct(">H iii ii B")
_SONAR_HEAD = struct.Struct(">H iii B")
_COUNTED = struct.Struct(">HB")

_MOTIONS = (Motion.STOPPED, Motion.FORWARD, Motion.BACKWARD, Motion.ROTATING)
_COMMAND_TYPE = {
    CommandName.RESET: MessageType.RESET,
    CommandName.STOP: MessageType.STOP,
    CommandName.GO_FRWD: MessageType.GO_FRWD,
    CommandName.GO_BKWD: MessageType.GO_BKWD,
    CommandName.TURN_LEFT: MessageType.TURN_LEFT,
    CommandName.TURN_RIGHT: MessageType.TURN_RIGHT,
    CommandName.VELOCITY: MessageType.VELOCITY,
}
_TYPE_COMMAND = {t: n for n, t in _COMMAND_TYPE.items()}
_READ_TYPE = {
    Reading.STATUS: MessageType.READ_STATUS,
    Reading.SONARS: MessageType.READ_SONARS,
    Reading.INFRARED: MessageType.READ_IR,
    Reading.BUMPERS: MessageType.READ_BUMPERS,
}
_TYPE_READ = {t: r for r, t in _READ_TYPE.items()}


def _pose(pose: Pose) -> tuple[int, int, int]:
    return (_fixed(pose.x, "x"), _fixed(pose.y, "y"), _fixed(pose.heading, "heading"))


def _unpose(x: int, y: int, heading: int) -> Pose:
    return Pose(x / 1e6, y / 1e6, heading / 1e6)


def _encode_command(command: Command) -> bytes:
    name = command.name
    if name in (CommandName.GO_FRWD, CommandName.GO_BKWD):
        assert command.speed is not None
        return _SPEED.pack(_fixed(command.speed, "speed"))
    if name in (CommandName.TURN_LEFT, CommandName.TURN_RIGHT):
        assert command.angle is not None
        return _SPEED.pack(_turn(command.angle))
    if name is CommandName.VELOCITY:
        assert command.linear is not None and command.angular is not None
        return _VELOCITY.pack(_fixed(command.linear, "linear"), _fixed(command.angular, "angular"))
    return b""


def _decode_command(name: CommandName, payload: bytes) -> Command:
    if name in (CommandName.GO_FRWD, CommandName.GO_BKWD):
        (speed,) = _SPEED.unpack(payload)
        return Command(name=name, speed=speed / 1e6)
    if name in (CommandName.TURN_LEFT, CommandName.TURN_RIGHT):
        (angle,) = _SPEED.unpack(payload)
        return Command(name=name, angle=angle / 1e6)
    if name is CommandName.VELOCITY:
        linear, angular = _VELOCITY.unpack(payload)
        return Command(name=name, linear=linear / 1e6, angular=angular / 1e6)
    _expect_empty(payload)
    return Command(name=name)


def _expect_empty(payload: bytes) -> None:
    if payload:
        raise struct.error(f"expected no payload, got {len(payload)} bytes")


class LabmateMessages:
    """The message set of ``docs/protocol.md``, version :data:`VERSION`."""

    def encode(self, message: Message) -> tuple[int, bytes]:
        """``(type, payload)`` for ``message``.  Raises ``ValueError`` naming the field
        and the value for a value the wire cannot carry (NaN, a range below zero, a
        pose beyond +-2 km, a speed beyond :data:`WIRE_MAX`, a turn finer than
        :data:`WIRE_MIN_TURN`), never ``OverflowError`` or ``struct.error``."""
        try:
            return self._encode(message)
        except struct.error as exc:  # a count or a code beyond its field
            raise ValueError(f"{type(message).__name__}: a field out of range ({exc})") from exc

    def _encode(self, message: Message) -> tuple[int, bytes]:
        match message:
            case Hello(version, session):
                if not 0 <= session < 2**32:
                    raise ValueError(f"session = {session!r} is not a uint32")
                return MessageType.HELLO, _HELLO.pack(version, session)
            case Ping():
                return MessageType.PING, b""
            case Execute(command):
                return _COMMAND_TYPE[command.name], _encode_command(command)
            case Read(what):
                return _READ_TYPE[what], b""
            case Ack():
                return MessageType.ACK, b""
            case Welcome(version, sonars, infrared, bumpers, world, digest):
                counts = _WELCOME.pack(version, sonars, infrared, bumpers)
                if not world and not digest:
                    return MessageType.WELCOME, counts  # no world: version 2's payload
                name = world.encode("utf-8")
                if len(name) > 64 or len(digest) != WORLD_DIGEST_SIZE:
                    raise ProtocolError(
                        f"WELCOME: a world name of at most 64 bytes ({len(name)}) and a "
                        f"digest of {WORLD_DIGEST_SIZE} bytes ({len(digest)})"
                    )
                return MessageType.WELCOME, counts + bytes([len(name)]) + name + digest
            case Status(age, pose, linear, angular, motion):
                return MessageType.STATUS, _STATUS.pack(
                    _age_ms(age),
                    *_pose(pose),
                    _fixed(linear, "linear"),
                    _fixed(angular, "angular"),
                    _MOTIONS.index(motion),
                )
            case Sonars(age, pose, ranges, ages):
                if len(ranges) != len(ages):
                    raise ValueError(f"{len(ranges)} ranges but {len(ages)} firing times")
                body = [_SONAR_HEAD.pack(_age_ms(age), *_pose(pose), len(ranges))]
                body += [
                    _PAIR.pack(_range_mm(r), _age_ms(a)) for r, a in zip(ranges, ages, strict=True)
                ]
                return MessageType.SONARS, b"".join(body)
            case Infrared(age, ranges):
                head = _COUNTED.pack(_age_ms(age), len(ranges))
                body = [_AGE.pack(_range_mm(r)) for r in ranges]
                return MessageType.INFRARED, head + b"".join(body)
            case Bumpers(age, pressed):
                bits = bytearray((len(pressed) + 7) // 8)
                for i, p in enumerate(pressed):
                    bits[i // 8] |= int(p) << (i % 8)
                return MessageType.BUMPERS, _COUNTED.pack(_age_ms(age), len(pressed)) + bits
            case Error(code, text):
                raw = text.encode("utf-8")[:MAX_TEXT]
                return MessageType.ERROR, _U8.pack(code) + raw
        raise TypeError(f"not a message of this set: {message!r}")

    def decode(self, type_: int, payload: bytes) -> Message:
        """The message a frame carries.  Raises :class:`ProtocolError` for an unknown
        type or a payload that does not fit it."""
        try:
            return self._decode(type_, payload)
        except ProtocolError:
            raise
        except (struct.error, ValueError, IndexError, ValidationError) as exc:
            name = MessageType(type_).name
            reason = str(exc).splitlines()[0]
            raise ProtocolError(f"bad {name} payload ({len(payload)} bytes): {reason}") from exc

    def _decode(self, type_: int, payload: bytes) -> Message:
        if type_ not in MessageType._value2member_map_:
            raise UnknownType(f"unknown message type {type_:#04x}")
        kind = MessageType(type_)
        if kind in _TYPE_COMMAND:
            return Execute(_decode_command(_TYPE_COMMAND[kind], payload))
        if kind in _TYPE_READ:
            _expect_empty(payload)
            return Read(_TYPE_READ[kind])
        match kind:
            case MessageType.HELLO:
                return Hello(*_HELLO.unpack(payload))
            case MessageType.PING:
                _expect_empty(payload)
                return Ping()
            case MessageType.ACK:
                _expect_empty(payload)
                return Ack()
            case MessageType.WELCOME:
                version, sonars, infrared, bumpers = _WELCOME.unpack(payload[: _WELCOME.size])
                rest = payload[_WELCOME.size :]
                if not rest:
                    return Welcome(version, sonars, infrared, bumpers)
                size = rest[0]
                if len(rest) != 1 + size + WORLD_DIGEST_SIZE:
                    raise struct.error(f"WELCOME: {len(payload)} bytes for a {size}-byte name")
                name = rest[1 : 1 + size].decode("utf-8")
                digest = bytes(rest[1 + size :])
                return Welcome(version, sonars, infrared, bumpers, name, digest)
            case MessageType.STATUS:
                age, x, y, h, lin, ang, motion = _STATUS.unpack(payload)
                return Status(age / 1e3, _unpose(x, y, h), lin / 1e6, ang / 1e6, _MOTIONS[motion])
            case MessageType.SONARS:
                age, x, y, h, n = _SONAR_HEAD.unpack_from(payload)
                pairs = struct.unpack(f">{2 * n}H", payload[_SONAR_HEAD.size :])
                return Sonars(
                    age / 1e3,
                    _unpose(x, y, h),
                    tuple(_from_mm(r) for r in pairs[0::2]),
                    tuple(a / 1e3 for a in pairs[1::2]),
                )
            case MessageType.INFRARED:
                age, n = _COUNTED.unpack_from(payload)
                ranges = struct.unpack(f">{n}H", payload[_COUNTED.size :])
                return Infrared(age / 1e3, tuple(_from_mm(r) for r in ranges))
            case MessageType.BUMPERS:
                age, n = _COUNTED.unpack_from(payload)
                bits = payload[_COUNTED.size :]
                if len(bits) != (n + 7) // 8:
                    raise ProtocolError(f"{n} bumpers need {(n + 7) // 8} bytes, got {len(bits)}")
                pressed = tuple(bool(bits[i // 8] >> (i % 8) & 1) for i in range(n))
                return Bumpers(age / 1e3, pressed)
            case MessageType.ERROR:
                (code,) = _U8.unpack_from(payload)
                return Error(ErrorCode(code), payload[1:].decode("utf-8", errors="replace"))
        raise ProtocolError(f"message type {kind.name} has no decoder")  # pragma: no cover


LABMATE = LabmateMessages()
"""The default message set."""
