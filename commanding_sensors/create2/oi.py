"""The iRobot Create 2 Open Interface (OI), sans-I/O: bytes in, meanings out, and
back.  Nothing here opens a port or awaits; the driver (:mod:`.driver`) and the
emulator (:mod:`.emulator`) are thin shells around it, as h11 is around HTTP.

The facts are the Create 2 OI specification's (Roomba 600 based, August 2016),
each checked against a second source (``docs/create2.md`` says which where).

* Commands: one opcode byte, then its arguments; 16-bit values big-endian.  The OI
  has no framing, so a peer stays in step only by knowing the argument length of
  every opcode (:data:`ARGUMENTS`, :func:`command_length`), also of those nobody
  acts on (songs, LEDs, digit LEDs, schedules).  :class:`CommandDecoder` splits a
  byte stream into :class:`OICommand` objects; an unknown opcode is logged and
  skipped (one byte), as nothing else could tell where it ends.
* Sensor packets: ids 7-58 with their sizes (:data:`PACKET_SIZES`) and signedness,
  groups 0-6, 100, 101, 106, 107 (:data:`GROUPS`); :func:`encode_packets` and
  :func:`decode_packets` for Sensors (142) and Query List (149) replies.
* The stream (148): every 15 ms a frame ``19, n, id, data, ..., checksum`` whose
  bytes add up to 0 modulo 256; :class:`StreamDecoder` never raises, checks the
  checksum and the frame's own structure, and resynchronises after garbage.
* Drive (137) with its radius semantics (:func:`drive_wheels`), Drive Direct
  (145), the modes and Safe mode's fall back to Passive (:class:`ModeMachine`),
  and odometry from the wheel encoders with roll-over (:class:`EncoderOdometry`).
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import IntEnum

from ..robot import Pose

log = logging.getLogger(__name__)

BAUDRATE = 115200
"""The Create 2's default rate (8N1, no flow control); 19200 is the other."""
BAUD_CODES = {
    300: 0, 600: 1, 1200: 2, 2400: 3, 4800: 4, 9600: 5,
    14400: 6, 19200: 7, 28800: 8, 38400: 9, 57600: 10, 115200: 11,
}  # fmt: skip
"""Baud (129)'s argument for each rate."""
STREAM_PERIOD = 0.015
"""s between two stream frames."""
STREAM_HEADER = 19
WHEEL_BASE = 0.235
"""m between the wheels."""
WHEEL_DIAMETER = 0.072
COUNTS_PER_REV = 508.8
METRES_PER_COUNT = math.pi * WHEEL_DIAMETER / COUNTS_PER_REV
"""One encoder count's travel of a wheel (0.4446 mm)."""
MAX_WHEEL_SPEED = 500
"""mm/s, each wheel, Drive's velocity too."""
MAX_RADIUS = 2000
"""mm, Drive's largest radius of an arc."""
STRAIGHT = (-32768, 32767)
"""Drive radii meaning *straight* (0x8000 and 0x7FFF as signed 16-bit)."""
SPIN_CCW = 1
SPIN_CW = -1


class Opcode(IntEnum):
    """Every opcode of the Create 2 OI specification."""

    RESET = 7
    START = 128
    BAUD = 129
    CONTROL = 130
    """The old name of Safe (the Roomba 500 OI's); it takes Safe's effect."""
    SAFE = 131
    FULL = 132
    POWER = 133
    SPOT = 134
    CLEAN = 135
    MAX = 136
    DRIVE = 137
    MOTORS = 138
    LEDS = 139
    SONG = 140
    PLAY = 141
    SENSORS = 142
    SEEK_DOCK = 143
    MOTORS_PWM = 144
    DRIVE_DIRECT = 145
    DRIVE_PWM = 146
    STREAM = 148
    QUERY_LIST = 149
    PAUSE_RESUME_STREAM = 150
    SCHEDULING_LEDS = 162
    DIGIT_LEDS_RAW = 163
    DIGIT_LEDS_ASCII = 164
    BUTTONS = 165
    SCHEDULE = 167
    SET_DAY_TIME = 168
    STOP = 173


SONG = "song"
"""Song (140): a song number, a length n (1-16), then n (note, duration) pairs."""
COUNTED = "counted"
"""Stream (148), Query List (149): a count n, then n packet ids."""

ARGUMENTS: dict[Opcode, int | str] = {
    Opcode.RESET: 0,
    Opcode.START: 0,
    Opcode.BAUD: 1,
    Opcode.CONTROL: 0,
    Opcode.SAFE: 0,
    Opcode.FULL: 0,
    Opcode.POWER: 0,
    Opcode.SPOT: 0,
    Opcode.CLEAN: 0,
    Opcode.MAX: 0,
    Opcode.DRIVE: 4,
    Opcode.MOTORS: 1,
    Opcode.LEDS: 3,
    Opcode.SONG: SONG,
    Opcode.PLAY: 1,
    Opcode.SENSORS: 1,
    Opcode.SEEK_DOCK: 0,
    Opcode.MOTORS_PWM: 3,
    Opcode.DRIVE_DIRECT: 4,
    Opcode.DRIVE_PWM: 4,
    Opcode.STREAM: COUNTED,
    Opcode.QUERY_LIST: COUNTED,
    Opcode.PAUSE_RESUME_STREAM: 1,
    Opcode.SCHEDULING_LEDS: 2,
    Opcode.DIGIT_LEDS_RAW: 4,
    Opcode.DIGIT_LEDS_ASCII: 4,
    Opcode.BUTTONS: 1,
    Opcode.SCHEDULE: 15,
    Opcode.SET_DAY_TIME: 3,
    Opcode.STOP: 0,
}
"""The number of argument bytes after each opcode, or how to count them."""
_OPCODES = {int(op): op for op in Opcode}


def command_length(data: bytes | bytearray) -> int | None:
    """The whole length (opcode included) of the command ``data`` starts with, or
    ``None`` while ``data`` is too short to tell.  Raises ``KeyError`` for an
    opcode the specification does not have."""
    op = _OPCODES[data[0]]
    rule = ARGUMENTS[op]
    if isinstance(rule, int):
        return 1 + rule
    if rule == SONG:
        return None if len(data) < 3 else 3 + 2 * data[2]
    return None if len(data) < 2 else 2 + data[1]


@dataclass(frozen=True, slots=True)
class OICommand:
    """One command as a peer sent it: its opcode and its argument bytes."""

    opcode: Opcode
    args: bytes = b""

    def encode(self) -> bytes:
        return bytes([self.opcode]) + self.args


@dataclass
class CommandStats:
    commands: int = 0
    unknown: int = 0
    """Bytes skipped as opcodes the specification does not have."""


class CommandDecoder:
    """Bytes a host sent in, :class:`OICommand` objects out.  Never raises; keeps a
    command whose arguments have not all arrived for the next :meth:`feed`."""

    def __init__(self) -> None:
        self._buffer = bytearray()
        self.stats = CommandStats()

    def feed(self, data: bytes) -> list[OICommand]:
        buf = self._buffer
        buf += data
        out: list[OICommand] = []
        while buf:
            try:
                length = command_length(buf)
            except KeyError:
                self.stats.unknown += 1
                log.warning("OI: unknown opcode %d skipped", buf[0])
                del buf[0]
                continue
            if length is None or len(buf) < length:
                break
            out.append(OICommand(_OPCODES[buf[0]], bytes(buf[1:length])))
            self.stats.commands += 1
            del buf[:length]
        return out


# ---- sensor packets ----------------------------------------------------------------

PACKET_SIZES: dict[int, int] = {
    7: 1, 8: 1, 9: 1, 10: 1, 11: 1, 12: 1, 13: 1, 14: 1, 15: 1, 16: 1,
    17: 1, 18: 1, 19: 2, 20: 2, 21: 1, 22: 2, 23: 2, 24: 1, 25: 2, 26: 2,
    27: 2, 28: 2, 29: 2, 30: 2, 31: 2, 32: 1, 33: 2, 34: 1, 35: 1, 36: 1,
    37: 1, 38: 1, 39: 2, 40: 2, 41: 2, 42: 2, 43: 2, 44: 2, 45: 1, 46: 2,
    47: 2, 48: 2, 49: 2, 50: 2, 51: 2, 52: 1, 53: 1, 54: 2, 55: 2, 56: 2,
    57: 2, 58: 1,
}  # fmt: skip
"""Bytes of each single packet, ids 7 to 58."""
SIGNED = frozenset({19, 20, 23, 24, 39, 40, 41, 42, 54, 55, 56, 57})
"""Packets whose value is signed (two's complement); the encoder counts (43, 44)
are read unsigned: only their differences modulo 2**16 mean anything."""
GROUPS: dict[int, tuple[int, ...]] = {
    0: tuple(range(7, 27)),
    1: tuple(range(7, 17)),
    2: tuple(range(17, 21)),
    3: tuple(range(21, 27)),
    4: tuple(range(27, 35)),
    5: tuple(range(35, 43)),
    6: tuple(range(7, 43)),
    100: tuple(range(7, 59)),
    101: tuple(range(43, 59)),
    106: tuple(range(46, 52)),
    107: tuple(range(54, 59)),
}
"""The group packets and the single packets each bundles, in order.  The
specification has no groups 102-105."""


class Packet(IntEnum):
    """The packets the driver reads, by the specification's names."""

    BUMPS_WHEEL_DROPS = 7
    CLIFF_LEFT = 9
    CLIFF_FRONT_LEFT = 10
    CLIFF_FRONT_RIGHT = 11
    CLIFF_RIGHT = 12
    DISTANCE = 19
    ANGLE = 20
    CHARGING_STATE = 21
    VOLTAGE = 22
    OI_MODE = 35
    REQUESTED_VELOCITY = 39
    REQUESTED_RADIUS = 40
    REQUESTED_RIGHT_VELOCITY = 41
    REQUESTED_LEFT_VELOCITY = 42
    LEFT_ENCODER = 43
    RIGHT_ENCODER = 44
    LIGHT_BUMPER = 45
    LIGHT_BUMP_LEFT = 46
    LIGHT_BUMP_FRONT_LEFT = 47
    LIGHT_BUMP_CENTER_LEFT = 48
    LIGHT_BUMP_CENTER_RIGHT = 49
    LIGHT_BUMP_FRONT_RIGHT = 50
    LIGHT_BUMP_RIGHT = 51


LIGHT_BUMP_SIGNALS = tuple(range(46, 52))
"""The six light-bump signal strengths (0-4095): left, front left, centre left,
centre right, front right, right; bit ``i`` of packet 45 is sensor ``i``'s."""
CLIFFS = (9, 10, 11, 12)
"""Cliff left, front left, front right, right."""
BUMP_RIGHT, BUMP_LEFT, DROP_RIGHT, DROP_LEFT = 0x01, 0x02, 0x04, 0x08
"""Packet 7's bits."""
MAX_LIGHT_SIGNAL = 4095
_CLIFF_NAMES = ("left", "front left", "front right", "right")


@dataclass(frozen=True)
class Hazards:
    """The bumpers and the hazard sensors at one moment: what a stream frame says
    (:meth:`of`), what an emulator reports."""

    bumps: tuple[bool, bool] = (False, False)
    """(left, right)"""
    wheel_drops: tuple[bool, bool] = (False, False)
    """(left, right)"""
    cliffs: tuple[bool, bool, bool, bool] = (False, False, False, False)
    """left, front left, front right, right"""

    @classmethod
    def of(cls, values: dict[int, int]) -> Hazards:
        bits = values.get(Packet.BUMPS_WHEEL_DROPS, 0)
        c = [bool(values.get(i, 0)) for i in CLIFFS]
        return cls(
            bumps=(bool(bits & BUMP_LEFT), bool(bits & BUMP_RIGHT)),
            wheel_drops=(bool(bits & DROP_LEFT), bool(bits & DROP_RIGHT)),
            cliffs=(c[0], c[1], c[2], c[3]),
        )

    def why(self) -> str:
        """The hazard in words ("" if none)."""
        parts = [f"cliff {n}" for n, c in zip(_CLIFF_NAMES, self.cliffs, strict=True) if c]
        parts += [
            f"wheel drop {n}" for n, d in zip(("left", "right"), self.wheel_drops, strict=True) if d
        ]
        return ", ".join(parts)


def expand(ids: Iterable[int]) -> list[int]:
    """The single packets ``ids`` stand for, groups opened, in order.  Raises
    ``KeyError`` naming an id the specification does not have."""
    out: list[int] = []
    for i in ids:
        if i in GROUPS:
            out.extend(GROUPS[i])
        elif i in PACKET_SIZES:
            out.append(i)
        else:
            raise KeyError(i)
    return out


def packet_size(packet_id: int) -> int:
    """Bytes of packet ``packet_id``, a group's the sum of its packets'.  Raises
    ``KeyError`` for an id the specification does not have."""
    if packet_id in GROUPS:
        return sum(PACKET_SIZES[i] for i in GROUPS[packet_id])
    return PACKET_SIZES[packet_id]


def _codec(packet_id: int) -> struct.Struct:
    size = PACKET_SIZES[packet_id]
    letter = "b" if size == 1 else "h"
    return struct.Struct(">" + (letter if packet_id in SIGNED else letter.upper()))


_CODECS = {i: _codec(i) for i in PACKET_SIZES}


def encode_value(packet_id: int, value: int) -> bytes:
    """One single packet's bytes; ``value`` is clamped into the packet's range (an
    emulator reports the nearest value it can, never fails a reply)."""
    codec = _CODECS[packet_id]
    bits = 8 * codec.size
    if packet_id in SIGNED:
        lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    else:
        lo, hi = 0, (1 << bits) - 1
    if packet_id in (43, 44):
        value %= 1 << 16  # the counters roll over
    return codec.pack(min(max(int(value), lo), hi))


def encode_packets(ids: Iterable[int], values: Mapping[int, int]) -> bytes:
    """The reply to Sensors or Query List asking for ``ids`` (groups opened): each
    packet's bytes in order, 0 for a packet ``values`` lacks."""
    return b"".join(encode_value(i, values.get(i, 0)) for i in expand(ids))


def decode_packets(ids: Iterable[int], data: bytes) -> dict[int, int]:
    """The values in a Sensors or Query List reply to ``ids``.  Raises
    ``ValueError`` when ``data`` is not exactly as long as the reply must be."""
    singles = expand(ids)
    need = sum(PACKET_SIZES[i] for i in singles)
    if len(data) != need:
        raise ValueError(f"a reply to packets {list(ids)} has {need} bytes, not {len(data)}")
    out: dict[int, int] = {}
    at = 0
    for i in singles:
        codec = _CODECS[i]
        (out[i],) = codec.unpack_from(data, at)
        at += codec.size
    return out


# ---- the stream ----------------------------------------------------------------------


def checksum(body: bytes) -> int:
    """The byte that makes ``body`` plus it add up to 0 modulo 256."""
    return -sum(body) & 0xFF


def encode_stream_frame(ids: Iterable[int], values: Mapping[int, int]) -> bytes:
    """One stream frame for the packets ``ids`` (a group's id is followed by the
    whole group's data, as the robot sends it)."""
    payload = bytearray()
    for i in ids:
        payload.append(i)
        payload += encode_packets([i], values)
    if len(payload) > 255:
        raise ValueError(f"a stream frame carries at most 255 bytes, not {len(payload)}")
    body = bytes([STREAM_HEADER, len(payload)]) + payload
    return body + bytes([checksum(body)])


def stream_request(ids: Iterable[int]) -> bytes:
    """Stream (148) asking for ``ids``."""
    ids = list(ids)
    return bytes([Opcode.STREAM, len(ids), *ids])


def stream_frame_bytes(ids: Iterable[int]) -> int:
    """Bytes of one stream frame of ``ids``: header, count, ids, data, checksum."""
    ids = list(ids)
    return 3 + len(ids) + sum(packet_size(i) for i in ids)


@dataclass(frozen=True, slots=True)
class StreamFrame:
    """One intact stream frame: each single packet's value (groups opened)."""

    values: dict[int, int]


@dataclass
class StreamStats:
    frames: int = 0
    checksum_errors: int = 0
    malformed: int = 0
    """Frames of an unexpected length, or whose checksum held but whose ids and
    sizes did not add up."""
    skipped_bytes: int = 0


def parse_payload(payload: bytes) -> dict[int, int] | None:
    """A stream frame's ``id, data...`` pairs, or ``None`` if they do not add up."""
    values: dict[int, int] = {}
    at = 0
    while at < len(payload):
        packet_id = payload[at]
        at += 1
        try:
            size = packet_size(packet_id)
            singles = expand([packet_id])
        except KeyError:
            return None
        if at + size > len(payload):
            return None
        values.update(decode_packets(singles, payload[at : at + size]))
        at += size
    return values


class StreamDecoder:
    """Stream bytes in, :class:`StreamFrame` objects out.  Never raises on any input.

    A frame is taken only when its checksum holds *and* its ids and sizes fill its
    length exactly; otherwise the header byte is dropped and the search for the
    next header (19) starts inside the bad frame, so a good frame right behind a
    bad one (or behind a reply to Sensors) is not lost.

    ``ids``: the packets the host asked to stream.  Given, a header announcing any
    other length is refused at once (as libcreate does), so a stray 19 cannot hold
    back the frames behind it while its made-up length fills; without, such a
    header waits for at most 258 bytes.
    """

    def __init__(self, ids: Iterable[int] | None = None) -> None:
        self._buffer = bytearray()
        self.stats = StreamStats()
        ids = None if ids is None else tuple(ids)
        self.expected = None if ids is None else stream_frame_bytes(ids) - 3
        """The count byte a frame of ``ids`` carries, if known."""
        self._layout = None if ids is None else _layout(ids)

    @property
    def buffered(self) -> int:
        return len(self._buffer)

    def feed(self, data: bytes) -> list[StreamFrame]:
        buf = self._buffer
        buf += data
        out: list[StreamFrame] = []
        while True:
            start = buf.find(STREAM_HEADER)
            if start < 0:
                self._skip(len(buf))
                return out
            self._skip(start)
            if len(buf) < 2:
                return out
            if self.expected is not None and buf[1] != self.expected:
                self._reject("malformed")
                continue
            end = 3 + buf[1]
            if len(buf) < end:
                return out
            if sum(buf[:end]) & 0xFF:
                self._reject("checksum_errors")
                continue
            values = self._fast(buf) if self._layout is not None else None
            if values is None:
                values = parse_payload(bytes(buf[2 : end - 1]))
            if values is None:
                self._reject("malformed")
                continue
            out.append(StreamFrame(values))
            self.stats.frames += 1
            del buf[:end]

    def _fast(self, buf: bytearray) -> dict[int, int] | None:
        """The frame as the ids asked for, in one unpack (``None``: not that layout,
        the general parser decides)."""
        assert self._layout is not None
        layout, ids = self._layout
        if len(buf) < 2 + layout.size:
            return None
        fields = layout.unpack_from(buf, 2)
        if fields[0::2] != ids:
            return None
        return dict(zip(ids, fields[1::2], strict=True))

    def _skip(self, count: int) -> None:
        if count:
            self.stats.skipped_bytes += count
            del self._buffer[:count]

    def _reject(self, counter: str) -> None:
        setattr(self.stats, counter, getattr(self.stats, counter) + 1)
        log.debug("OI stream: a frame rejected (%s)", counter)
        self._skip(1)


def _layout(ids: tuple[int, ...]) -> tuple[struct.Struct, tuple[int, ...]] | None:
    """One struct for a whole frame payload of single packets ``ids`` (id byte,
    then its data, each), or ``None`` if a group is among them."""
    if any(i in GROUPS or i not in _CODECS for i in ids):
        return None
    return struct.Struct(">" + "".join("B" + _CODECS[i].format[1:] for i in ids)), ids


# ---- driving ---------------------------------------------------------------------------


def _i16(value: int) -> int:
    """``value`` modulo 2**16 as a signed 16-bit number."""
    value &= 0xFFFF
    return value - 0x10000 if value & 0x8000 else value


def _clamp_wheel(v: int) -> int:
    return min(max(v, -MAX_WHEEL_SPEED), MAX_WHEEL_SPEED)


def drive(velocity: int, radius: int) -> bytes:
    """Drive (137): ``velocity`` mm/s (-500..500), ``radius`` mm (-2000..2000, or
    one of :data:`STRAIGHT`, :data:`SPIN_CCW`, :data:`SPIN_CW`).  Raises
    ``ValueError`` beyond them."""
    if not -MAX_WHEEL_SPEED <= velocity <= MAX_WHEEL_SPEED:
        raise ValueError(f"Drive velocity {velocity} mm/s: the OI takes -500..500")
    if radius not in STRAIGHT and not -MAX_RADIUS <= radius <= MAX_RADIUS:
        raise ValueError(f"Drive radius {radius} mm: the OI takes -2000..2000 or straight")
    return struct.pack(">Bhh", Opcode.DRIVE, velocity, radius)


def drive_direct(right: int, left: int) -> bytes:
    """Drive Direct (145): the right wheel's then the left wheel's mm/s
    (-500..500 each).  Raises ``ValueError`` beyond them."""
    for name, v in (("right", right), ("left", left)):
        if not -MAX_WHEEL_SPEED <= v <= MAX_WHEEL_SPEED:
            raise ValueError(f"Drive Direct {name} wheel {v} mm/s: the OI takes -500..500")
    return struct.pack(">Bhh", Opcode.DRIVE_DIRECT, right, left)


def wheel_speeds(linear: float, angular: float, wheel_base: float = WHEEL_BASE) -> tuple[int, int]:
    """(right, left) wheel mm/s for ``linear`` m/s and ``angular`` rad/s,
    rounded; when a wheel would exceed 500 mm/s both are scaled down together, so
    the robot keeps the curvature asked for and goes slower."""
    right = (linear + angular * wheel_base / 2) * 1000
    left = (linear - angular * wheel_base / 2) * 1000
    scale = max(abs(right), abs(left), MAX_WHEEL_SPEED) / MAX_WHEEL_SPEED
    return round(right / scale), round(left / scale)


def drive_wheels(args: bytes, wheel_base: float = WHEEL_BASE) -> tuple[int, int]:
    """What Drive (137)'s four argument bytes ask of the wheels: (right, left)
    mm/s.  Straight for radius 0x8000 or 0x7FFF; a spin in place at ``velocity``
    for radius 1 (counter-clockwise) and -1 (clockwise); otherwise an arc of that
    radius about a centre on the left (positive) or the right (negative), the
    robot's centre at ``velocity``.  Values out of range are clamped (what the
    firmware does with them is not documented); the outer wheel is capped at 500,
    both wheels scaled together."""
    velocity, radius = struct.unpack(">hh", args)
    velocity = _clamp_wheel(velocity)
    if radius in STRAIGHT:
        return velocity, velocity
    if radius == SPIN_CCW:
        return velocity, -velocity
    if radius == SPIN_CW:
        return -velocity, velocity
    radius = min(max(radius, -MAX_RADIUS), MAX_RADIUS)
    half = wheel_base * 1000 / 2
    right = velocity * (radius + half) / radius
    left = velocity * (radius - half) / radius
    scale = max(abs(right), abs(left), MAX_WHEEL_SPEED) / MAX_WHEEL_SPEED
    return round(right / scale), round(left / scale)


def drive_direct_wheels(args: bytes) -> tuple[int, int]:
    """What Drive Direct (145)'s four argument bytes ask: (right, left) mm/s,
    clamped to -500..500."""
    right, left = struct.unpack(">hh", args)
    return _clamp_wheel(right), _clamp_wheel(left)


# ---- modes -----------------------------------------------------------------------------


class Mode(IntEnum):
    """The OI mode, as packet 35 reports it."""

    OFF = 0
    PASSIVE = 1
    SAFE = 2
    FULL = 3


ACTUATORS = frozenset(
    {
        Opcode.DRIVE,
        Opcode.DRIVE_DIRECT,
        Opcode.DRIVE_PWM,
        Opcode.MOTORS,
        Opcode.MOTORS_PWM,
        Opcode.LEDS,
        Opcode.SCHEDULING_LEDS,
        Opcode.DIGIT_LEDS_RAW,
        Opcode.DIGIT_LEDS_ASCII,
        Opcode.PLAY,
    }
)
"""Commands the robot carries out only in Safe or Full mode."""
_TO_PASSIVE = {Opcode.START, Opcode.POWER, Opcode.SPOT, Opcode.CLEAN, Opcode.MAX, Opcode.SEEK_DOCK}


@dataclass
class ModeMachine:
    """The OI mode and what moves it.

    Start (128) takes the OI from Off to Passive (and back to Passive from any
    mode); Safe (131, or the old Control, 130) and Full (132) need the OI started;
    Stop (173) and Reset (7) leave it (Off); the cleaning commands and Power end in
    Passive.  In Safe mode a cliff, a wheel drop or the charger drops the OI to
    Passive and stops the motors (:meth:`hazard`); Full mode ignores them.
    """

    mode: Mode = Mode.OFF
    fallbacks: int = field(default=0)
    """Times Safe mode fell back to Passive on a hazard."""

    def command(self, opcode: Opcode) -> Mode:
        """The mode after ``opcode`` (it may be unchanged)."""
        if opcode in _TO_PASSIVE:
            if opcode is Opcode.START or self.mode is not Mode.OFF:
                self.mode = Mode.PASSIVE
        elif opcode in (Opcode.SAFE, Opcode.CONTROL):
            if self.mode is not Mode.OFF:
                self.mode = Mode.SAFE
        elif opcode is Opcode.FULL:
            if self.mode is not Mode.OFF:
                self.mode = Mode.FULL
        elif opcode in (Opcode.STOP, Opcode.RESET):
            self.mode = Mode.OFF
        return self.mode

    def accepts(self, opcode: Opcode) -> bool:
        """Whether the robot acts on ``opcode`` now: the actuators only in Safe or
        Full mode, everything but Start (and Reset) only once the OI is started."""
        if opcode in ACTUATORS:
            return self.mode in (Mode.SAFE, Mode.FULL)
        return self.mode is not Mode.OFF or opcode in (Opcode.START, Opcode.RESET)

    def hazard(self, cliff: bool, wheel_drop: bool, charger: bool = False) -> bool:
        """Note the hazard sensors; True when this drops Safe mode to Passive (the
        caller then stops the motors)."""
        if self.mode is Mode.SAFE and (cliff or wheel_drop or charger):
            self.mode = Mode.PASSIVE
            self.fallbacks += 1
            return True
        return False


# ---- odometry ----------------------------------------------------------------------------


def count_delta(previous: int, current: int) -> int:
    """Counts a wheel turned between two readings of its 16-bit encoder counter, the
    roll-over undone: the shortest way round (a wheel never turns 32768 counts,
    14.6 m, between two readings)."""
    return _i16(current - previous)


class EncoderOdometry:
    """The pose from the wheel encoders (packets 43 and 44), in the frame of the
    first reading: the robot starts at (0, 0, 0).

    Each update moves the robot along the arc the two wheels' travel describes
    (exact for a constant curvature between two readings).  ``metres_per_count``
    and ``wheel_base`` are the Create 2's unless given.
    """

    def __init__(
        self,
        metres_per_count: float = METRES_PER_COUNT,
        wheel_base: float = WHEEL_BASE,
    ) -> None:
        self.metres_per_count = metres_per_count
        self.wheel_base = wheel_base
        self.pose = Pose(0.0, 0.0, 0.0)
        self._last: tuple[int, int] | None = None

    def rebase(self) -> None:
        """Take the next reading as the new reference, the pose kept: after a gap
        in the readings (a link loss, a robot reset), whose counters may have moved
        any way, nothing is known of the travel in between."""
        self._last = None

    def update(self, left: int, right: int) -> tuple[float, float]:
        """Note a reading of the counters; the (left, right) metres travelled since
        the previous one (0, 0 on the first)."""
        if self._last is None:
            self._last = (left, right)
            return 0.0, 0.0
        dl = count_delta(self._last[0], left) * self.metres_per_count
        dr = count_delta(self._last[1], right) * self.metres_per_count
        self._last = (left, right)
        self.pose = advance(self.pose, dl, dr, self.wheel_base)
        return dl, dr


def advance(pose: Pose, left: float, right: float, wheel_base: float) -> Pose:
    """``pose`` after the left wheel travelled ``left`` m and the right ``right``."""
    ds = (left + right) / 2
    dtheta = (right - left) / wheel_base
    heading = pose.heading
    if abs(dtheta) < 1e-12:
        return Pose(pose.x + ds * math.cos(heading), pose.y + ds * math.sin(heading), heading)
    radius = ds / dtheta
    new = heading + dtheta
    x = pose.x + radius * (math.sin(new) - math.sin(heading))
    y = pose.y - radius * (math.cos(new) - math.cos(heading))
    return Pose(x, y, math.atan2(math.sin(new), math.cos(new)))
