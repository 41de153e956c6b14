"""ARCOS packets: bytes to packets and packets to bytes, nothing about what they mean
beyond a command's argument.  Sans-I/O, as h11 is, and as :mod:`..serial.framing`
is for the LABMATE.

A packet on the wire (``docs/pioneer.md``, "Framing")::

    FA FB  COUNT  BODY (COUNT - 2 bytes)  CHECKSUM (2 bytes, high byte first)

``COUNT`` is the number of bytes after it (body and checksum); the body's first
byte is the packet's type (a command's number from the host, a reply's or a SIP's
type from the robot).  The checksum adds the body as big-endian 16-bit words,
keeps 16 bits, and XORs a last odd byte into the low byte (:func:`checksum`).

A command's argument follows its number: ``3B`` and a little-endian u16 for a
positive int, ``1B`` and the u16 magnitude for a negative one, ``2B``, a length
byte and the bytes for a string (:func:`encode_command`, :func:`decode_command`).

:class:`PacketDecoder` never raises: it returns whole packets, keeps a partial one
for the next call, skips garbage up to the next header, drops a packet whose
checksum fails (and counts it), and, given the time, drops a packet that stalls
for more than 100 ms mid-way, as the robot's receiver does.
"""

from __future__ import annotations

import logging
import struct
from dataclasses import dataclass
from enum import IntEnum

__all__ = [
    "HEADER",
    "MAX_PACKET",
    "ArgKind",
    "CommandPacket",
    "DecoderStats",
    "Op",
    "Packet",
    "PacketDecoder",
    "checksum",
    "decode_command",
    "encode_command",
    "encode_packet",
]

log = logging.getLogger(__name__)

HEADER = b"\xfa\xfb"
MAX_PACKET = 200
"""Bytes of the longest packet, header to checksum."""
MIN_COUNT = 3
"""A type byte and the checksum."""
MAX_COUNT = MAX_PACKET - len(HEADER) - 1
STALL = 0.1
"""Seconds without a byte after which a packet in progress is dropped."""
_U16 = struct.Struct("<H")


def worth_logging(count: int) -> bool:
    """Whether the ``count``-th of a repeated warning is logged: the 1st, 10th,
    100th... (the rest at debug level; the counters say how many there were)."""
    while count >= 10 and count % 10 == 0:
        count //= 10
    return count == 1


class Op(IntEnum):
    """Command numbers (``ArCommands.h``).  ``SYNC0``/``SYNC1``/``SYNC2`` share
    their numbers with ``PULSE``/``OPEN``/``CLOSE``: which one a packet is depends on
    the connection's state."""

    PULSE = 0
    OPEN = 1
    CLOSE = 2
    ENABLE = 4
    SETA = 5
    SETV = 6
    SETO = 7
    MOVE = 8
    ROTATE = 9
    SETRV = 10
    VEL = 11
    HEAD = 12
    DHEAD = 13
    CONFIG = 18
    RVEL = 21
    SETRA = 23
    SONAR = 28
    STOP = 29
    VEL2 = 32
    BUMPSTALL = 44
    HOSTBAUD = 50
    ESTOP = 55

    SYNC0 = 0
    SYNC1 = 1
    SYNC2 = 2


class ArgKind(IntEnum):
    """The byte that says what a command's argument is."""

    INT = 0x3B
    NEGATIVE_INT = 0x1B
    STRING = 0x2B


def checksum(body: bytes) -> int:
    """The ARCOS checksum of a packet's body (type byte included)."""
    total = 0
    pairs = len(body) - len(body) % 2
    for i in range(0, pairs, 2):
        total = (total + (body[i] << 8 | body[i + 1])) & 0xFFFF
    if len(body) % 2:
        total ^= body[-1]
    return total


def encode_packet(body: bytes) -> bytes:
    """``body`` (type byte first) framed for the wire.  ``ValueError`` for a body
    that does not fit one packet (a caller's bug, never a peer's)."""
    count = len(body) + 2
    if not MIN_COUNT <= count <= MAX_COUNT:
        raise ValueError(f"a packet body of {len(body)} bytes; it takes 1 to {MAX_COUNT - 2}")
    return HEADER + bytes([count]) + body + checksum(body).to_bytes(2, "big")


def encode_command(op: int, arg: int | bytes | None = None) -> bytes:
    """Command ``op`` with an optional int (-65535..65535) or string argument, framed.
    ``ValueError`` for an argument the wire cannot carry."""
    if not 0 <= op <= 0xFF:
        raise ValueError(f"command number {op} is not a byte")
    body = bytes([op])
    if isinstance(arg, bool):
        raise ValueError(f"command {op}: a bool is not an argument ({arg!r})")
    if isinstance(arg, int):
        if not -0xFFFF <= arg <= 0xFFFF:
            raise ValueError(f"command {op}: argument {arg} is beyond ±65535")
        kind = ArgKind.INT if arg >= 0 else ArgKind.NEGATIVE_INT
        body += bytes([kind]) + _U16.pack(abs(arg))
    elif isinstance(arg, bytes):
        if len(arg) > 0xFF:
            raise ValueError(f"command {op}: a string of {len(arg)} bytes (at most 255)")
        body += bytes([ArgKind.STRING, len(arg)]) + arg
    return encode_packet(body)


@dataclass(frozen=True, slots=True)
class Packet:
    """One intact packet: its ``type`` (the body's first byte) and the rest of its
    body, ``data``."""

    type: int
    data: bytes = b""


@dataclass(frozen=True, slots=True)
class CommandPacket:
    """A command as the robot reads it: its number and argument (``None``: none)."""

    op: int
    arg: int | bytes | None = None


def decode_command(packet: Packet) -> CommandPacket | None:
    """The command a host sent, or ``None`` when its argument is malformed (an
    unknown argument kind, or fewer bytes than it announces)."""
    data = packet.data
    if not data:
        return CommandPacket(packet.type)
    kind = data[0]
    if kind in (ArgKind.INT, ArgKind.NEGATIVE_INT):
        if len(data) < 3:
            return None
        (value,) = _U16.unpack_from(data, 1)
        return CommandPacket(packet.type, value if kind == ArgKind.INT else -value)
    if kind == ArgKind.STRING:
        if len(data) < 2 or len(data) < 2 + data[1]:
            return None
        return CommandPacket(packet.type, bytes(data[2 : 2 + data[1]]))
    return None


@dataclass
class DecoderStats:
    """What a :class:`PacketDecoder` has seen, counted since it was made."""

    packets: int = 0
    """Intact packets returned."""
    checksum_errors: int = 0
    """Packets dropped because their checksum did not match."""
    bad_counts: int = 0
    """Headers whose count byte no packet can have."""
    stalled: int = 0
    """Packets dropped because the line went quiet for over 100 ms mid-packet."""
    skipped_bytes: int = 0
    """Bytes thrown away while looking for a header."""


class PacketDecoder:
    """Bytes in, :class:`Packet` objects out.  Never raises on any input.

    After a bad packet the decoder drops the first byte of its header and looks
    for the next header in what it already holds, so a good packet right behind a
    bad one is not lost.
    """

    def __init__(self) -> None:
        self.stats = DecoderStats()
        self._buffer = bytearray()
        self._last: float | None = None

    @property
    def buffered(self) -> int:
        """Bytes held back as the start of a packet not complete yet."""
        return len(self._buffer)

    def feed(self, data: bytes, now: float | None = None) -> list[Packet]:
        """Add ``data`` (received at ``now``, seconds, if given); return the packets
        it completes, in order.  When more than :data:`STALL` seconds passed since
        the last byte, a packet left incomplete is dropped first (its first byte,
        then the rest is searched again: a whole packet may lie inside it)."""
        packets: list[Packet] = []
        if now is not None:
            if self._buffer and self._last is not None and now - self._last > STALL:
                self._count("stalled", f"{len(self._buffer)} bytes of a packet, then silence")
                self._parse(packets, stalled=True)
            self._last = now
        self._buffer += data
        self._parse(packets, stalled=False)
        return packets

    def _parse(self, packets: list[Packet], *, stalled: bool) -> None:
        buf = self._buffer
        while True:
            start = buf.find(HEADER)
            if start < 0:
                keep = 1 if buf[-1:] == HEADER[:1] and not stalled else 0  # half a header?
                self._skip(len(buf) - keep)
                return
            self._skip(start)
            if len(buf) < 3:
                if stalled:
                    self._skip(len(buf))
                return
            count = buf[2]
            if not MIN_COUNT <= count <= MAX_COUNT:
                self._reject("bad_counts", f"count byte {count}")
                continue
            end = 3 + count
            if len(buf) < end:
                if not stalled:
                    return
                self._skip(1)  # it never came whole
                continue
            body = bytes(buf[3 : end - 2])
            sent = buf[end - 2] << 8 | buf[end - 1]
            if sent != checksum(body):
                self._reject("checksum_errors", f"checksum {sent:#06x} of a type {body[0]} packet")
                continue
            packets.append(Packet(body[0], body[1:]))
            self.stats.packets += 1
            del buf[:end]

    def _skip(self, count: int) -> None:
        if count:
            self.stats.skipped_bytes += count
            del self._buffer[:count]

    def _reject(self, counter: str, why: str) -> None:
        self._count(counter, why)
        self._skip(1)

    def _count(self, counter: str, why: str) -> None:
        count = getattr(self.stats, counter) + 1
        setattr(self.stats, counter, count)
        level = logging.WARNING if worth_logging(count) else logging.DEBUG
        log.log(level, "arcos: dropped a packet: %s (%s: %d so far)", why, counter, count)
