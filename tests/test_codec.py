"""The codec without any port: framing, message set, resynchronisation."""

from __future__ import annotations

import logging
import math

import pytest

from commanding_sensors import Command, Motion, Pose
from commanding_sensors.serial.codec import Codec, Malformed
from commanding_sensors.serial.framing import (
    OVERHEAD,
    SYNC,
    FrameDecoder,
    WireFrame,
    crc16,
    encode_frame,
)
from commanding_sensors.serial.messages import (
    LABMATE,
    Ack,
    Bumpers,
    Error,
    ErrorCode,
    Execute,
    Hello,
    Infrared,
    Message,
    Ping,
    ProtocolError,
    Read,
    Reading,
    Sonars,
    Status,
    Welcome,
)

EVERY_MESSAGE = [
    Hello(),
    Ping(),
    *(Execute(c) for c in (Command.reset(), Command.stop(), Command.go_forward(0.3))),
    *(Execute(c) for c in (Command.go_backward(0.25), Command.turn_left(15.0))),
    *(Execute(c) for c in (Command.turn_right(90.0), Command.velocity(-0.2, 0.5))),
    *(Read(r) for r in Reading),
    Ack(),
    Welcome(1, 24, 8, 8),
    Status(0.012, Pose(1.5, -2.25, 3.141593), 0.3, -0.1, Motion.FORWARD),
    Sonars(0.0, Pose(0.0, 0.0, 0.0), (1.0, math.inf, 0.5), (0.3, 0.2, 0.1)),
    Infrared(0.005, (math.inf, 0.1)),
    Bumpers(0.0, (True, False, False, True, False, False, False, False, True)),
    Error(ErrorCode.ROBOT_ERROR, "bumper pressed"),
]


def test_crc_is_ccitt_false() -> None:
    assert crc16(b"123456789") == 0x29B1


@pytest.mark.parametrize("message", EVERY_MESSAGE, ids=lambda m: type(m).__name__)
def test_every_message_round_trips(message: Message) -> None:
    codec = Codec()
    [received] = codec.feed(codec.encode(513, message))
    assert received.seq == 513
    assert received.message == message


def test_frame_layout() -> None:
    wire = encode_frame(WireFrame(0x12, 0x0102, b"\x00\x04\x93\xe0"))
    assert wire[:2] == SYNC
    assert wire[2:7] == bytes([4, 4 ^ 0xFF, 0x12, 0x01, 0x02])
    assert wire[7:11] == b"\x00\x04\x93\xe0"
    assert int.from_bytes(wire[11:], "big") == crc16(wire[2:11])
    assert len(wire) == 4 + OVERHEAD


def stream_of(count: int) -> tuple[list[WireFrame], bytes]:
    frames = [WireFrame(0x20 + i % 4, i, bytes(range(i % 7))) for i in range(count)]
    return frames, b"".join(encode_frame(f) for f in frames)


def test_any_split_gives_the_same_frames() -> None:
    frames, wire = stream_of(5)
    for cut in range(len(wire) + 1):
        decoder = FrameDecoder()
        assert decoder.feed(wire[:cut]) + decoder.feed(wire[cut:]) == frames
    decoder = FrameDecoder()
    assert [f for b in wire for f in decoder.feed(bytes([b]))] == frames
    assert decoder.buffered == 0


def test_garbage_is_skipped_and_counted() -> None:
    frames, wire = stream_of(3)
    junk = b"\x00\xaa\x13\xaa\xaa\x55\x07"
    decoder = FrameDecoder()
    assert decoder.feed(junk + wire + junk[:1]) == frames
    assert decoder.stats.skipped_bytes >= len(junk) - 2
    assert decoder.stats.frames == 3


def test_corrupt_frame_is_rejected_and_the_next_one_kept(caplog: pytest.LogCaptureFixture) -> None:
    frames, wire = stream_of(3)
    bad = bytearray(wire)
    bad[len(encode_frame(frames[0])) - 1] ^= 0x40  # the first frame's CRC
    decoder = FrameDecoder()
    with caplog.at_level(logging.WARNING):
        assert decoder.feed(bytes(bad)) == frames[1:]
    assert decoder.stats.checksum_errors == 1
    assert "CRC mismatch" in caplog.text


def test_oversized_and_bad_header_are_rejected() -> None:
    decoder = FrameDecoder(max_payload=8)
    big = encode_frame(WireFrame(1, 1, bytes(9)))
    small = encode_frame(WireFrame(1, 2, b"ok"))
    assert decoder.feed(big + small) == [WireFrame(1, 2, b"ok")]
    assert decoder.stats.oversized == 1
    lying = bytearray(small)
    lying[3] ^= 0x01  # LEN_CHK no longer matches LEN
    assert decoder.feed(bytes(lying) + small) == [WireFrame(1, 2, b"ok")]
    assert decoder.stats.header_errors == 1


def test_encode_refuses_out_of_range_fields() -> None:
    with pytest.raises(ValueError):
        encode_frame(WireFrame(1, 70000, b""))
    with pytest.raises(ValueError):
        encode_frame(WireFrame(1, 1, bytes(256)))
    with pytest.raises(ValueError):
        LABMATE.encode(Sonars(0.0, Pose(0, 0, 0), (math.nan,), (0.0,)))
    with pytest.raises(ValueError):
        LABMATE.encode(Status(0.0, Pose(1e4, 0, 0), 0.0, 0.0, Motion.STOPPED))


def test_ranges_and_ages_saturate() -> None:
    sonars = Sonars(100.0, Pose(0, 0, 0), (70.0, 0.0004), (-1.0, math.inf))
    decoded = LABMATE.decode(*LABMATE.encode(sonars))
    assert isinstance(decoded, Sonars)
    assert decoded.ranges == (65.534, 0.0)
    assert decoded.ages == (0.0, 65.535)
    assert decoded.age == 65.535


@pytest.mark.parametrize(
    ("type_", "payload", "unknown"),
    [
        (0x42, b"", True),
        (0x12, b"\x00", False),  # GO-FRWD wants 4 bytes
        (0x12, b"\xff\xff\xff\xff", False),  # a negative speed: Command refuses it
        (0xA0, bytes(22) + b"\x09", False),  # motion 9 does not exist
        (0xA3, b"\x00\x00\x09\x00", False),  # 9 bumpers need 2 bytes
        (0xFF, b"\x63", False),  # error code 99 does not exist
        (0x01, b"\x01", False),  # a version 1 HELLO: no session id
    ],
)
def test_bad_payloads_are_malformed_not_raised(type_: int, payload: bytes, unknown: bool) -> None:
    with pytest.raises(ProtocolError):
        LABMATE.decode(type_, payload)
    codec = Codec()
    [received] = codec.feed(encode_frame(WireFrame(type_, 7, payload)))
    assert isinstance(received.message, Malformed)
    assert received.message.unknown_type is unknown
    assert codec.malformed == 1


def test_every_worked_example_in_the_protocol_doc_is_a_good_frame() -> None:
    from pathlib import Path

    doc = Path(__file__).parent.parent / "docs" / "protocol.md"
    lines = [ln.strip() for ln in doc.read_text().splitlines() if ln.startswith("    aa 55")]
    assert len(lines) == 21
    for line in lines:
        codec = Codec()
        wire = bytes.fromhex(line)
        [received] = codec.feed(wire)
        assert not isinstance(received.message, Malformed), line
        assert codec.encode(received.seq, received.message) == wire
