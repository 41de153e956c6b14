"""Fuzzing the codec with hypothesis: random bytes, random messages, mutated frames.

Derandomized and with bounded example counts, so it is deterministic and quick.
"""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from commanding_sensors import Command, Motion, Pose
from commanding_sensors.serial.codec import Codec
from commanding_sensors.serial.framing import FrameDecoder, WireFrame, encode_frame
from commanding_sensors.serial.messages import (
    LABMATE,
    Bumpers,
    Error,
    ErrorCode,
    Execute,
    Infrared,
    Message,
    ProtocolError,
    Read,
    Reading,
    Sonars,
    Status,
)

FUZZ = settings(
    max_examples=150,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)

frames = st.builds(
    WireFrame,
    st.integers(0, 255),
    st.integers(0, 0xFFFF),
    st.binary(max_size=40),
)
metres = st.floats(0.0, 60.0)
ranges = st.one_of(metres, st.just(math.inf))
ages = st.floats(0.0, 60.0)
poses = st.builds(Pose, st.floats(-2000, 2000), st.floats(-2000, 2000), st.floats(-4, 4))
commands = st.one_of(
    st.builds(Command.go_forward, st.floats(0.0, 2.0)),
    st.builds(Command.go_backward, st.floats(0.0, 2.0)),
    st.builds(Command.turn_left, st.floats(0.001, 360.0)),
    st.builds(Command.turn_right, st.floats(0.001, 360.0)),
    st.builds(Command.velocity, st.floats(-2.0, 2.0), st.floats(-4.0, 4.0)),
    st.sampled_from([Command.reset(), Command.stop()]),
)
messages = st.one_of(
    st.builds(Execute, commands),
    st.builds(Read, st.sampled_from(list(Reading))),
    st.builds(Status, ages, poses, st.floats(-2, 2), st.floats(-4, 4), st.sampled_from(Motion)),
    st.integers(0, 40).flatmap(
        lambda n: st.builds(
            Sonars,
            ages,
            poses,
            st.tuples(*[ranges] * n),
            st.tuples(*[ages] * n),
        )
    ),
    st.builds(Infrared, ages, st.lists(ranges, max_size=16).map(tuple)),
    st.builds(Bumpers, ages, st.lists(st.booleans(), max_size=20).map(tuple)),
    st.builds(Error, st.sampled_from(ErrorCode), st.text(max_size=60)),
)


@FUZZ
@given(st.binary(max_size=600))
def test_random_bytes_never_raise(data: bytes) -> None:
    codec = Codec()
    received = codec.feed(data)
    assert codec.stats.frames == len(received)
    assert codec.decoder.buffered <= 255 + 9


@FUZZ
@given(st.integers(0, 255), st.binary(max_size=300))
def test_decode_raises_only_protocol_error(type_: int, payload: bytes) -> None:
    try:
        LABMATE.decode(type_, payload)
    except ProtocolError:
        pass


@FUZZ
@given(st.lists(frames, max_size=6), st.data())
def test_frames_survive_any_chunking(sent: list[WireFrame], data: st.DataObject) -> None:
    wire = b"".join(encode_frame(f) for f in sent)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(wire)), max_size=8)))
    decoder = FrameDecoder()
    got = []
    for a, b in zip([0, *cuts], [*cuts, len(wire)], strict=True):
        got += decoder.feed(wire[a:b])
    assert got == sent


HALF_MM = 5.001e-4  # half the wire's unit, and a hair for float rounding


def close(a: float, b: float, tolerance: float) -> bool:
    return a == b or abs(a - b) <= tolerance


@FUZZ
@given(messages)
def test_messages_round_trip_to_wire_precision(message: Message) -> None:
    codec = Codec()
    [received] = codec.feed(codec.encode(1, message))
    got = received.message
    assert type(got) is type(message)
    match message:
        case Sonars():
            assert isinstance(got, Sonars)
            assert all(
                close(a, b, HALF_MM) for a, b in zip(got.ranges, message.ranges, strict=True)
            )
            assert all(close(a, b, HALF_MM) for a, b in zip(got.ages, message.ages, strict=True))
            assert all(close(a, b, 1e-6) for a, b in zip(got.pose, message.pose, strict=True))
        case Execute():
            assert isinstance(got, Execute)
            assert got.command.name == message.command.name
            for field in ("speed", "angle", "linear", "angular"):
                want = getattr(message.command, field)
                assert want is None or close(getattr(got.command, field), want, 1e-6)
        case Error():
            assert isinstance(got, Error)
            assert got.code == message.code
            assert message.text.startswith(got.text.rstrip("\ufffd"))
        case Status() | Infrared() | Bumpers() | Read():
            assert isinstance(got, Status | Infrared | Bumpers | Read)
            assert codec.encode(1, got) == codec.encode(1, message)


@FUZZ
@given(st.lists(frames, min_size=1, max_size=5), st.data())
def test_one_corrupted_byte_loses_exactly_its_frame(
    sent: list[WireFrame], data: st.DataObject
) -> None:
    wires = [encode_frame(f) for f in sent]
    wire = bytearray(b"".join(wires))
    at = data.draw(st.integers(0, len(wire) - 1))
    wire[at] ^= data.draw(st.integers(1, 255))
    hit, start = 0, 0
    while start + len(wires[hit]) <= at:
        start += len(wires[hit])
        hit += 1
    decoder = FrameDecoder()
    got = decoder.feed(bytes(wire)) + decoder.feed(bytes(300))  # zeros flush a pending fake
    assert got == sent[:hit] + sent[hit + 1 :]
    s = decoder.stats
    assert s.checksum_errors + s.header_errors + s.oversized >= (1 if at - start >= 2 else 0)


@FUZZ
@given(st.lists(frames, min_size=1, max_size=5), st.data())
def test_mutated_streams_yield_only_sent_frames(sent: list[WireFrame], data: st.DataObject) -> None:
    wire = bytearray(b"".join(encode_frame(f) for f in sent))
    for _ in range(data.draw(st.integers(1, 6))):
        at = data.draw(st.integers(0, len(wire)))
        match data.draw(st.sampled_from(["insert", "delete", "flip"])):
            case "insert":
                wire[at:at] = data.draw(st.binary(min_size=1, max_size=12))
            case "delete":
                del wire[at : at + data.draw(st.integers(1, 12))]
            case "flip" if at < len(wire):
                wire[at] ^= 1 << data.draw(st.integers(0, 7))
    decoder = FrameDecoder()
    got = decoder.feed(bytes(wire)) + decoder.feed(bytes(300))
    assert all(frame in sent for frame in got)
