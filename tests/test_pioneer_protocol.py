"""The ARCOS core without I/O: the fact sheet's test vectors, argument encoding, SIP
decoding with the odometry's wrap-around, the connection table, and fuzzing."""

from __future__ import annotations

import asyncio
import math
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from commanding_sensors.pioneer.connection import TABLE, Connection, Event, State
from commanding_sensors.pioneer.protocol import (
    CommandPacket,
    Op,
    Packet,
    PacketDecoder,
    checksum,
    decode_command,
    encode_command,
    encode_packet,
)
from commanding_sensors.pioneer.sip import P3DX, Odometry, Sip, decode_sip, velocities
from commanding_sensors.robot import Pose

FUZZ = settings(
    max_examples=200, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)

# The fact sheet's test vectors.
VECTORS = [
    (Op.SYNC0, None, "fa fb 03 00 00 00"),
    (Op.SYNC1, None, "fa fb 03 01 00 01"),
    (Op.SYNC2, None, "fa fb 03 02 00 02"),
    (Op.ENABLE, 1, "fa fb 06 04 3b 01 00 05 3b"),
    (Op.VEL, -200, "fa fb 06 0b 1b c8 00 d3 1b"),
]


@pytest.mark.parametrize(("op", "arg", "wire"), VECTORS)
def test_the_fact_sheets_vectors(op: Op, arg: int | None, wire: str) -> None:
    assert encode_command(op, arg) == bytes.fromhex(wire)
    (packet,) = PacketDecoder().feed(bytes.fromhex(wire))
    assert decode_command(packet) == CommandPacket(op, arg)


def test_the_checksum_xors_an_odd_last_byte_into_the_low_byte() -> None:
    assert checksum(b"\x01\x02\x03") == 0x0102 ^ 0x03
    assert checksum(b"\xff\xff\x00\x02") == 0x0001  # the sum keeps 16 bits


def test_arguments_int_negative_and_string() -> None:
    for arg in (0, 1, 65535, -1, -65535):
        (packet,) = PacketDecoder().feed(encode_command(Op.VEL, arg))
        assert decode_command(packet) == CommandPacket(Op.VEL, arg)
    (packet,) = PacketDecoder().feed(encode_command(Op.CONFIG, b"hello"))
    assert packet.data == b"\x2b\x05hello"
    assert decode_command(packet) == CommandPacket(Op.CONFIG, b"hello")
    with pytest.raises(ValueError, match="65535"):
        encode_command(Op.VEL, 70000)
    with pytest.raises(ValueError, match="bool"):
        encode_command(Op.VEL, True)
    assert decode_command(Packet(Op.VEL, b"\x3b\x01")) is None  # short
    assert decode_command(Packet(Op.VEL, b"\x99\x01\x00")) is None  # unknown kind


def test_a_bad_checksum_is_dropped_and_counted_and_the_next_packet_kept() -> None:
    good = encode_command(Op.ENABLE, 1)
    bad = bytearray(good)
    bad[-1] ^= 0x55
    decoder = PacketDecoder()
    packets = decoder.feed(b"\x00garbage" + bytes(bad) + good)
    assert [p.type for p in packets] == [Op.ENABLE]
    assert decoder.stats.checksum_errors == 1
    assert decoder.stats.skipped_bytes > 0


def test_a_packet_that_stalls_for_over_100_ms_is_dropped() -> None:
    packet = encode_command(Op.VEL, 300)
    decoder = PacketDecoder()
    assert decoder.feed(packet[:4], now=1.0) == []
    assert decoder.feed(packet[4:], now=1.2) == []
    assert decoder.stats.stalled == 1 and decoder.buffered == 0
    assert decoder.feed(packet, now=1.25) == [Packet(Op.VEL, packet[4:-2])]
    # Split in time but within 100 ms: kept.
    assert decoder.feed(packet[:5], now=2.0) == []
    assert len(decoder.feed(packet[5:], now=2.05)) == 1


def sip_body(
    x: int = 0,
    y: int = 0,
    th: int = 0,
    left: int = 0,
    right: int = 0,
    stall_bumpers: int = 0,
    control: int = 0,
    flags: int = 1,
    sonars: tuple[tuple[int, int], ...] = (),
    rotation: int | None = None,
) -> bytes:
    """A SIP written field by field from the fact sheet."""
    body = struct.pack(
        "<HHhhhBHhHBB", x, y, th, left, right, 125, stall_bumpers, control, flags, 0, len(sonars)
    )
    body += b"".join(struct.pack("<BH", n, r) for n, r in sonars)
    body += bytes(5)
    if rotation is not None:
        body += struct.pack("<HBh", 125, 0, rotation)
    return body


def test_a_sip_decodes_field_by_field() -> None:
    body = sip_body(
        x=0x8123,  # bit 15 is not part of the position
        y=77,
        th=-1024,
        left=100,
        right=300,
        stall_bumpers=0x0001 | 0b101 << 1 | 0x0100 | 0b11 << 9,
        control=512,
        flags=0b0111,
        sonars=((3, 1500), (12, 800)),
    )
    sip = decode_sip(0x33, body)
    assert sip is not None
    assert (sip.moving, sip.x, sip.y, sip.heading) == (True, 0x0123, 77, -1024)
    assert (sip.left, sip.right, sip.battery, sip.control) == (100, 300, 125, 512)
    assert sip.left_stall and sip.right_stall
    assert sip.rear_bumpers == 0b101 and sip.front_bumpers == 0b11
    assert sip.motors_enabled and sip.sonar_arrays == 0b011
    assert sip.sonars == ((3, 1500), (12, 800))
    assert sip.rotation is None
    linear, angular = velocities(sip)
    assert linear == pytest.approx(0.2)
    assert angular == pytest.approx(100 * P3DX.diff_conv)
    with_rotation = decode_sip(0x32, sip_body(rotation=-155))
    assert with_rotation is not None and not with_rotation.moving
    assert velocities(with_rotation)[1] == pytest.approx(math.radians(-15.5))
    assert decode_sip(0x20, body) is None  # not a SIP
    assert decode_sip(0x32, body[:10]) is None
    assert decode_sip(0x32, sip_body(sonars=((1, 2),))[:-7]) is None  # readings cut short


def _sip(x: int, y: int, th: int) -> Sip:
    sip = decode_sip(0x32, sip_body(x=x & 0x7FFF, y=y & 0x7FFF, th=th))
    assert sip is not None
    return sip


def test_odometry_goes_on_across_the_15_bit_wrap_and_the_heading_turn() -> None:
    odometry = Odometry()
    assert odometry.update(_sip(0x7F00, 10, 2040)) == Pose(0.0, 0.0, 0.0)
    # 0x200 units along the firmware's x across the wrap (0x7F00 -> 0x0100), and
    # the heading 16 units on across ±2048.  The first heading is our 0, so the
    # firmware's x lies at -2040 units in our frame.
    pose = odometry.update(_sip(0x0100, 10, -2040))
    assert pose.heading == pytest.approx(16 * P3DX.angle_conv)
    step = 0x200 * P3DX.dist_conv / 1000
    assert pose.x == pytest.approx(step * math.cos(-2040 * P3DX.angle_conv))
    assert pose.y == pytest.approx(step * math.sin(-2040 * P3DX.angle_conv))
    odometry.rebase(Pose(1.0, 2.0, 0.5))
    assert odometry.update(_sip(5, 5, 0)) == Pose(1.0, 2.0, 0.5)
    pose = odometry.update(_sip(5 + 1000, 5, 0))  # along the firmware's heading 0
    step = 1000 * P3DX.dist_conv / 1000
    assert pose.x == pytest.approx(1.0 + step * math.cos(0.5))
    assert pose.y == pytest.approx(2.0 + step * math.sin(0.5))


@given(st.lists(st.integers(-400, 400), min_size=1, max_size=60), st.integers(0, 0x7FFF))
@FUZZ
def test_odometry_matches_the_sum_of_its_steps(steps: list[int], start: int) -> None:
    """Each step below a quarter of the range, the unwrapped position is the sum."""
    odometry = Odometry()
    odometry.update(_sip(start, 0, 0))
    total = 0
    for step in steps:
        total += step
        pose = odometry.update(_sip(start + total, 0, 0))
    assert pose.x == pytest.approx(total * P3DX.dist_conv / 1000, abs=1e-9)


def test_the_connection_syncs_opens_and_recovers_a_robot_left_open() -> None:
    c = Connection()
    assert c.start() == [encode_command(Op.SYNC0)]
    assert c.receive(Packet(0)) == [encode_command(Op.SYNC1)]
    assert c.receive(Packet(1)) == [encode_command(Op.SYNC2)]
    out = c.receive(Packet(2, b"Robbie\0Pioneer\0p3dx\0"))
    assert c.state is State.OPEN and (c.name, c.robot_class, c.subclass) == (
        "Robbie",
        "Pioneer",
        "p3dx",
    )
    assert out == [
        encode_command(Op.OPEN),
        encode_command(Op.ENABLE, 1),
        encode_command(Op.SONAR, 1),
    ]
    sip = Packet(0x32, sip_body())
    assert c.receive(sip) == [] and c.delivered == sip
    assert c.close() == [encode_command(Op.STOP), encode_command(Op.CLOSE)]
    # A robot left open: a SIP during the sync closes it and starts again.
    c = Connection()
    c.start()
    assert c.receive(sip) == [encode_command(Op.CLOSE), encode_command(Op.SYNC0)]
    assert c.state is State.SYNC0 and c.delivered is None
    assert c.timeout() == [encode_command(Op.SYNC0)]
    c.receive(Packet(0))
    assert c.receive(Packet(2)) == [encode_command(Op.SYNC0)]  # out of turn
    for echo in (0, 1, 2):
        c.receive(Packet(echo))
    assert state_of(c) is State.OPEN
    assert c.timeout() == []  # open, no SIP: lost
    assert state_of(c) is State.IDLE


def state_of(connection: Connection) -> State:
    """(A call, so the type checker does not keep an earlier narrowing.)"""
    return connection.state


def test_every_state_but_closed_has_a_way_out() -> None:
    for state in State:
        if state is not State.CLOSED:
            assert (state, Event.CLOSE) in TABLE
    for (_, _), (target, _) in TABLE.items():
        assert isinstance(target, State)


packets = st.builds(
    lambda op, arg: encode_command(op, arg),
    st.integers(0, 255),
    st.one_of(st.none(), st.integers(-0xFFFF, 0xFFFF), st.binary(max_size=40)),
)


@given(st.binary(max_size=600))
@FUZZ
def test_no_byte_string_makes_the_decoder_raise(data: bytes) -> None:
    decoder = PacketDecoder()
    for packet in decoder.feed(data):
        decode_command(packet)
        decode_sip(packet.type, packet.data)
        Connection().receive(packet)
    assert decoder.buffered <= 200


@given(st.lists(packets, min_size=1, max_size=8), st.binary(max_size=30), st.data())
@FUZZ
def test_packets_survive_garbage_and_a_corrupted_one_is_dropped(
    wires: list[bytes], garbage: bytes, data: st.DataObject
) -> None:
    hit = data.draw(st.integers(0, len(wires) - 1))
    corrupted = bytearray(wires[hit])
    position = data.draw(st.integers(3, len(corrupted) - 1))
    corrupted[position] ^= data.draw(st.integers(1, 255))
    stream = b"".join(garbage + (bytes(corrupted) if i == hit else w) for i, w in enumerate(wires))
    decoder = PacketDecoder()
    # A header inside a packet's body can swallow what follows until the line has
    # been quiet for 100 ms; then what it held is searched again.
    received = decoder.feed(stream, now=0.0) + decoder.feed(b"", now=1.0)
    got = [encode_packet(bytes([p.type]) + p.data) for p in received]
    others = [w for i, w in enumerate(wires) if i != hit]
    # Every intact packet arrives, in order; the corrupted one is dropped and counted.
    it = iter(got)
    assert all(any(g == w for g in it) for w in others)
    assert bytes(corrupted) not in got
    assert decoder.stats.checksum_errors >= 1


@given(st.lists(st.one_of(st.binary(max_size=80), packets), max_size=12))
@FUZZ
def test_no_byte_string_makes_the_emulator_raise(chunks: list[bytes]) -> None:
    """The emulator's side reads whatever comes (garbage, commands in any phase)
    without raising, answers only whole packets, and keeps its queue bounded."""
    from commanding_sensors.pioneer.emulator import ArcosEmulator
    from commanding_sensors.testing import RecordingRobot

    async def feed() -> list[bytes]:
        sent: list[bytes] = []
        emulator = ArcosEmulator(RecordingRobot(keep=False))
        emulator.attach(sent.append)
        for chunk in chunks:
            emulator.feed(chunk)
        assert emulator._jobs.qsize() <= emulator._jobs.maxsize
        return sent

    for reply in asyncio.run(feed()):
        (packet,) = PacketDecoder().feed(reply)
        assert packet.type in (0, 1, 2)  # only SYNC echoes before OPEN's SIPs
