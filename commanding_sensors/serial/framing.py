"""The framing layer: frames in bytes, bytes in frames, nothing about what they mean.

A frame on the wire (all multi-byte fields big-endian)::

    offset  size  field
    0       2     SYNC     0xAA 0x55
    2       1     LEN      payload length n, 0..max_payload
    3       1     LEN_CHK  LEN xor 0xFF
    4       1     TYPE     message type (the message set gives it a meaning)
    5       2     SEQ      sequence number, 0..65535
    7       n     PAYLOAD
    7+n     2     CRC      CRC-16/CCITT-FALSE over bytes 2 .. 7+n-1 (LEN..PAYLOAD)

``LEN_CHK`` lets the decoder reject a corrupted length at once instead of waiting
for a payload that will never come; the CRC covers everything after the marker.

:class:`FrameDecoder` is sans-I/O (as h11 is): :meth:`~FrameDecoder.feed` takes any
bytes, returns the whole frames they complete, keeps a partial frame for the next
call, skips garbage up to the next start marker, and never raises.  Every rejected
frame is counted in :attr:`FrameDecoder.stats` and logged (a warning for the 1st, 10th,
100th... of each kind: :func:`worth_logging`).
"""

from __future__ import annotations

import binascii
import logging
import struct
from dataclasses import dataclass

log = logging.getLogger(__name__)

SYNC = b"\xaa\x55"
HEADER = struct.Struct(">2sBBBH")
"""SYNC, LEN, LEN_CHK, TYPE, SEQ."""
CRC = struct.Struct(">H")
OVERHEAD = HEADER.size + CRC.size
"""Bytes a frame adds to its payload: 9."""
MAX_PAYLOAD = 255
SEQ_MODULO = 1 << 16


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not reflected, no final xor).

    ``binascii.crc_hqx`` is the CCITT CRC; started at 0xFFFF it is this variant
    (check value: ``crc16(b"123456789") == 0x29B1``).
    """
    return binascii.crc_hqx(data, 0xFFFF)


def worth_logging(count: int) -> bool:
    """Whether the ``count``-th of a repeated warning is logged: the 1st, 10th,
    100th, 1000th... (the rest at debug level), so a flood of garbage costs a few
    lines, not one a frame; the counters say exactly how many there were."""
    while count >= 10 and count % 10 == 0:
        count //= 10
    return count == 1


@dataclass(frozen=True, slots=True)
class WireFrame:
    """One frame: a message ``type`` (0..255), a ``seq`` (0..65535) and its payload."""

    type: int
    seq: int
    payload: bytes = b""


def encode_frame(frame: WireFrame) -> bytes:
    """The frame's bytes on the wire.  Raises ``ValueError`` for a field out of range
    (a bug in the caller, never in what a peer sent)."""
    n = len(frame.payload)
    if not 0 <= n <= MAX_PAYLOAD:
        raise ValueError(f"payload of {n} bytes; a frame carries at most {MAX_PAYLOAD}")
    if not 0 <= frame.type <= 0xFF or not 0 <= frame.seq < SEQ_MODULO:
        raise ValueError(f"type {frame.type} or seq {frame.seq} out of range")
    body = HEADER.pack(SYNC, n, n ^ 0xFF, frame.type, frame.seq)[2:] + frame.payload
    return SYNC + body + CRC.pack(crc16(body))


@dataclass
class FramingStats:
    """What a :class:`FrameDecoder` has seen, counted since it was made."""

    frames: int = 0
    """Whole, intact frames returned."""
    checksum_errors: int = 0
    """Frames whose CRC did not match."""
    header_errors: int = 0
    """Headers whose ``LEN_CHK`` did not match ``LEN``."""
    oversized: int = 0
    """Headers announcing more than ``max_payload`` bytes."""
    skipped_bytes: int = 0
    """Bytes thrown away while looking for a start marker."""


class FrameDecoder:
    """Bytes in, :class:`WireFrame` objects out.  Never raises on any input.

    ``max_payload`` (at most 255) is the longest payload accepted; a header that
    announces more is an *oversized* frame.  After any error the decoder drops the
    first byte of the bad frame and looks for the next start marker in what it
    already holds, so a good frame right behind a bad one is not lost.
    """

    def __init__(self, max_payload: int = MAX_PAYLOAD) -> None:
        if not 0 <= max_payload <= MAX_PAYLOAD:
            raise ValueError(f"max_payload must be 0..{MAX_PAYLOAD}, not {max_payload}")
        self.max_payload = max_payload
        self.stats = FramingStats()
        self._buffer = bytearray()

    @property
    def buffered(self) -> int:
        """Bytes held back as the start of a frame not complete yet."""
        return len(self._buffer)

    def feed(self, data: bytes) -> list[WireFrame]:
        """Add ``data``; return the frames completed by it, in order."""
        buf = self._buffer
        buf += data
        frames: list[WireFrame] = []
        while True:
            start = buf.find(SYNC)
            if start < 0:
                # Keep a last 0xAA: it may be the first half of a marker.
                keep = 1 if buf[-1:] == SYNC[:1] else 0
                self._skip(len(buf) - keep)
                return frames
            self._skip(start)
            if len(buf) < HEADER.size:
                return frames
            _, n, check, type_, seq = HEADER.unpack_from(buf)
            if n ^ check != 0xFF:
                self._reject("header_errors", f"length {n} fails its check byte {check:#04x}")
                continue
            if n > self.max_payload:
                self._reject("oversized", f"frame announces {n} bytes (max {self.max_payload})")
                continue
            end = HEADER.size + n + CRC.size
            if len(buf) < end:
                return frames
            (crc,) = CRC.unpack_from(buf, end - CRC.size)
            if crc != crc16(bytes(buf[2 : end - CRC.size])):
                self._reject("checksum_errors", f"CRC mismatch in a {n}-byte frame (seq {seq})")
                continue
            frames.append(WireFrame(type_, seq, bytes(buf[HEADER.size : end - CRC.size])))
            self.stats.frames += 1
            del buf[:end]

    def _skip(self, count: int) -> None:
        if count:
            self.stats.skipped_bytes += count
            del self._buffer[:count]

    def _reject(self, counter: str, why: str) -> None:
        count = getattr(self.stats, counter) + 1
        setattr(self.stats, counter, count)
        level = logging.WARNING if worth_logging(count) else logging.DEBUG
        log.log(level, "framing: rejected a frame: %s (%s: %d so far)", why, counter, count)
        # Drop the marker's first byte; the next search starts inside the bad frame.
        self._skip(1)
