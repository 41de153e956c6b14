"""The Create 2 Open Interface core (``create2.oi``) against the specification's
tables, written out here again from the specification (its page numbers), so a
mistake in the module's tables shows as a difference; and fuzzed with hypothesis."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from commanding_sensors.create2 import oi
from commanding_sensors.create2.oi import Mode, ModeMachine, Opcode

FUZZ = settings(
    max_examples=200, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)

# The specification's command list (pp. 8-22): opcode -> the command's whole length
# in bytes, opcode included, for the fixed ones.
SPEC_FIXED_LENGTHS = {
    7: 1,  # Reset
    128: 1,  # Start
    129: 2,  # Baud, a baud code
    130: 1,  # Control (Safe's old name)
    131: 1,  # Safe
    132: 1,  # Full
    133: 1,  # Power
    134: 1,  # Spot
    135: 1,  # Clean
    136: 1,  # Max
    137: 5,  # Drive: velocity i16, radius i16
    138: 2,  # Motors: one bit field
    139: 4,  # LEDs: bits, power colour, power intensity
    141: 2,  # Play: a song number
    142: 2,  # Sensors: a packet id
    143: 1,  # Seek Dock
    144: 4,  # PWM Motors: main brush, side brush, vacuum
    145: 5,  # Drive Direct: right i16, left i16
    146: 5,  # Drive PWM: right i16, left i16
    150: 2,  # Pause/Resume Stream: 0 or 1
    162: 3,  # Scheduling LEDs: weekday bits, scheduling bits
    163: 5,  # Digit LEDs Raw: four digits
    164: 5,  # Digit LEDs ASCII: four characters
    165: 2,  # Buttons: one bit field
    167: 16,  # Schedule: days, then hour and minute for each of the seven days
    168: 4,  # Set Day/Time: day, hour, minute
    173: 1,  # Stop
}
SPEC_VARIABLE = {140, 148, 149}  # Song; Stream and Query List


def test_every_opcode_of_the_specification_and_no_other() -> None:
    assert {int(op) for op in Opcode} == set(SPEC_FIXED_LENGTHS) | SPEC_VARIABLE
    assert set(oi.ARGUMENTS) == set(Opcode)


@pytest.mark.parametrize("opcode", sorted(SPEC_FIXED_LENGTHS))
def test_fixed_command_lengths(opcode: int) -> None:
    length = SPEC_FIXED_LENGTHS[opcode]
    assert oi.command_length(bytes([opcode]) + bytes(length - 1)) == length


def test_variable_command_lengths() -> None:
    # Song: number, length n, then n (note, duration) pairs
    assert oi.command_length(bytes([140])) is None
    assert oi.command_length(bytes([140, 0])) is None
    assert oi.command_length(bytes([140, 0, 16])) == 3 + 32
    assert oi.command_length(bytes([140, 3, 1])) == 5
    # Stream and Query List: n, then n ids
    for opcode in (148, 149):
        assert oi.command_length(bytes([opcode])) is None
        assert oi.command_length(bytes([opcode, 3])) == 5


def test_a_peer_stays_in_step_through_commands_nobody_acts_on() -> None:
    song = bytes([140, 1, 2, 60, 32, 62, 32])
    leds = bytes([139, 4, 128, 255])
    digits = bytes([164, 65, 66, 67, 68])
    schedule = bytes([167, 0x7F, *range(14)])
    drive = oi.drive_direct(100, -100)
    stream = bytes([148, 2, 7, 45])
    wire = bytes([200]) + song + leds + bytes([0]) + digits + schedule + drive + stream
    decoder = oi.CommandDecoder()
    # fed one byte at a time: the lengths, not the chunks, delimit the commands
    got = [c for b in wire for c in decoder.feed(bytes([b]))]
    assert [c.opcode for c in got] == [
        Opcode.SONG,
        Opcode.LEDS,
        Opcode.DIGIT_LEDS_ASCII,
        Opcode.SCHEDULE,
        Opcode.DRIVE_DIRECT,
        Opcode.STREAM,
    ]
    assert decoder.stats.unknown == 2  # 200 and 0 are no opcodes
    assert got[4].args == drive[1:]
    assert got[5].args == bytes([2, 7, 45])


# The specification's sensor packet list (pp. 22-35): id -> bytes.
SPEC_SIZES = {i: 1 for i in range(7, 19)}
SPEC_SIZES.update({19: 2, 20: 2, 21: 1, 22: 2, 23: 2, 24: 1, 25: 2, 26: 2})
SPEC_SIZES.update({i: 2 for i in range(27, 32)})
SPEC_SIZES.update({32: 1, 33: 2, 34: 1, 35: 1, 36: 1, 37: 1, 38: 1})
SPEC_SIZES.update({i: 2 for i in range(39, 45)})
SPEC_SIZES.update({45: 1, **{i: 2 for i in range(46, 52)}, 52: 1, 53: 1})
SPEC_SIZES.update({i: 2 for i in range(54, 58)})
SPEC_SIZES[58] = 1
SPEC_GROUPS = {  # id -> (first, last, bytes)
    0: (7, 26, 26),
    1: (7, 16, 10),
    2: (17, 20, 6),
    3: (21, 26, 10),
    4: (27, 34, 14),
    5: (35, 42, 12),
    6: (7, 42, 52),
    100: (7, 58, 80),
    101: (43, 58, 28),
    106: (46, 51, 12),
    107: (54, 58, 9),
}


@pytest.mark.parametrize("packet", sorted(SPEC_SIZES))
def test_packet_sizes(packet: int) -> None:
    assert oi.packet_size(packet) == SPEC_SIZES[packet]


@pytest.mark.parametrize("group", sorted(SPEC_GROUPS))
def test_group_sizes(group: int) -> None:
    first, last, size = SPEC_GROUPS[group]
    assert oi.GROUPS[group] == tuple(range(first, last + 1))
    assert oi.packet_size(group) == size


def test_no_other_packet_ids() -> None:
    assert set(oi.PACKET_SIZES) | set(oi.GROUPS) == set(SPEC_SIZES) | set(SPEC_GROUPS)
    for missing in (*range(102, 106), 59, 99, 255):
        with pytest.raises(KeyError):
            oi.packet_size(missing)


def test_sensor_replies_round_trip_with_signs() -> None:
    values = {19: -12, 20: 5, 22: 15000, 23: -800, 24: -3, 43: 65535, 44: 7, 35: 2, 46: 4095}
    data = oi.encode_packets([100], values)
    assert len(data) == 80
    back = oi.decode_packets([100], data)
    assert {k: back[k] for k in values} == values
    assert back[8] == 0
    with pytest.raises(ValueError, match="80 bytes"):
        oi.decode_packets([100], data[:-1])


# ---- the stream ------------------------------------------------------------------------

IDS = [7, 9, 10, 11, 12, 35, 43, 44, 45, *range(46, 52)]


def test_a_stream_frame_as_the_specification_draws_it() -> None:
    # p. 22: [19][5][29][2][25][13][0][163]: packets 29 (2 bytes) and 13 (1 byte)
    frame = bytes([19, 5, 29, 2, 25, 13, 0, 163])
    assert sum(frame) % 256 == 0
    (got,) = oi.StreamDecoder().feed(frame)
    assert got.values == {29: 2 * 256 + 25, 13: 0}
    assert oi.encode_stream_frame([29, 13], {29: 537, 13: 0}) == frame


def test_the_decoder_checks_the_checksum_and_resynchronises() -> None:
    good = oi.encode_stream_frame(IDS, {7: 3, 43: 1000, 44: 65000, 35: 2})
    bad = bytearray(good)
    bad[5] ^= 0x10
    decoder = oi.StreamDecoder()
    frames = decoder.feed(b"\x13\x02garbage" + bytes(bad) + good + good[:7])
    assert [f.values[43] for f in frames] == [1000]
    assert decoder.stats.checksum_errors >= 1
    (rest,) = decoder.feed(good[7:])
    assert rest.values[44] == 65000


stream_values = st.fixed_dictionaries({i: st.integers(0, 255) for i in (7, 35, 45)})


@FUZZ
@given(st.binary(max_size=300))
def test_the_stream_parser_never_raises(data: bytes) -> None:
    decoder = oi.StreamDecoder()
    for frame in decoder.feed(data):
        assert frame.values
    assert decoder.buffered <= len(data)


@FUZZ
@given(st.binary(max_size=120), stream_values, st.integers(1, 40))
def test_the_stream_parser_finds_a_frame_after_any_garbage(
    garbage: bytes, values: dict[int, int], chunk: int
) -> None:
    good = oi.encode_stream_frame(IDS, values)
    for decoder, repeats in (
        (oi.StreamDecoder(IDS), 2),
        (oi.StreamDecoder(), 2 + 258 // len(good)),
    ):
        # a stray header with a made-up length holds at most 258 bytes back
        wire = garbage + good * repeats
        frames = [
            f for at in range(0, len(wire), chunk) for f in decoder.feed(wire[at : at + chunk])
        ]
        # the last good frame is always found; garbage may only ever look like extra frames
        assert frames and frames[-1].values[7] == values[7]
        assert frames[-1].values[45] == values[45]


@FUZZ
@given(st.binary(max_size=80))
def test_the_command_decoder_never_raises(data: bytes) -> None:
    decoder = oi.CommandDecoder()
    for command in decoder.feed(data):
        assert command.encode() and oi.command_length(command.encode()) == len(command.encode())


# ---- Drive and Drive Direct ----------------------------------------------------------------


def test_drive_encodings() -> None:
    # p. 13: drive in reverse at 200 mm/s, turning on a 500 mm radius: [137][255][56][1][244]
    assert oi.drive(-200, 500) == bytes([137, 255, 56, 1, 244])
    assert oi.drive(100, -32768)[3:] == b"\x80\x00"
    assert oi.drive(100, 32767)[3:] == b"\x7f\xff"
    # right 100 mm/s (0x0064) first, then left -100 (0xFF9C), high bytes first
    assert oi.drive_direct(100, -100) == bytes([145, 0x00, 0x64, 0xFF, 0x9C])
    with pytest.raises(ValueError, match="velocity"):
        oi.drive(501, 0)
    with pytest.raises(ValueError, match="radius"):
        oi.drive(100, 2001)
    with pytest.raises(ValueError, match="left"):
        oi.drive_direct(0, -501)


@pytest.mark.parametrize(
    ("velocity", "radius", "right", "left"),
    [
        (200, -32768, 200, 200),  # straight, 0x8000
        (200, 32767, 200, 200),  # straight, 0x7FFF
        (-150, -32768, -150, -150),  # straight back
        (100, 1, 100, -100),  # spin counter-clockwise
        (100, -1, -100, 100),  # spin clockwise
        (200, 1000, round(200 * 1117.5 / 1000), round(200 * 882.5 / 1000)),  # arc left
        (200, -1000, round(200 * 882.5 / 1000), round(200 * 1117.5 / 1000)),  # arc right
        (-200, 500, round(-200 * 617.5 / 500), round(-200 * 382.5 / 500)),  # backwards arc
        (0, 500, 0, 0),
    ],
)
def test_drive_radius_semantics(velocity: int, radius: int, right: int, left: int) -> None:
    args = oi.drive(velocity, radius)[1:]
    assert oi.drive_wheels(args) == (right, left)


def test_a_tight_arc_caps_the_outer_wheel() -> None:
    right, left = oi.drive_wheels(struct.pack(">hh", 500, 200))
    assert right == 500 and 0 < left < right  # the curvature kept, the robot slower
    assert left / right == pytest.approx((200 - 117.5) / (200 + 117.5), abs=0.01)


def test_wheel_speeds_keep_the_curvature() -> None:
    assert oi.wheel_speeds(0.2, 0.0) == (200, 200)
    assert oi.wheel_speeds(0.0, 1.0) == (118, -118)
    right, left = oi.wheel_speeds(0.5, 2.0)
    assert right == 500 and (right - left) / (right + left) == pytest.approx(
        2.0 * 0.235 / 2 / 0.5, abs=0.01
    )


# ---- modes and odometry -----------------------------------------------------------------------


def test_modes() -> None:
    m = ModeMachine()
    assert m.command(Opcode.SAFE) is Mode.OFF  # not started yet
    assert not m.accepts(Opcode.DRIVE_DIRECT)
    assert m.command(Opcode.START) is Mode.PASSIVE
    assert not m.accepts(Opcode.DRIVE_DIRECT) and m.accepts(Opcode.SENSORS)
    assert m.command(Opcode.SAFE) is Mode.SAFE and m.accepts(Opcode.DRIVE)
    assert not m.hazard(cliff=False, wheel_drop=False)
    assert m.hazard(cliff=True, wheel_drop=False)
    assert m.command(Opcode.SENSORS) is Mode.PASSIVE
    assert m.command(Opcode.FULL) is Mode.FULL
    assert not m.hazard(cliff=True, wheel_drop=True)
    assert m.command(Opcode.SENSORS) is Mode.FULL
    assert m.command(Opcode.SAFE) is Mode.SAFE
    assert m.hazard(cliff=False, wheel_drop=True) and m.fallbacks == 2
    assert m.command(Opcode.STOP) is Mode.OFF


def test_encoder_counts_roll_over() -> None:
    assert oi.count_delta(65530, 4) == 10
    assert oi.count_delta(4, 65530) == -10
    odometry = oi.EncoderOdometry()
    odometry.update(65000, 65000)
    counts = round(1.0 / oi.METRES_PER_COUNT)  # a metre, across the roll-over
    odometry.update((65000 + counts) % 65536, (65000 + counts) % 65536)
    assert odometry.pose.x == pytest.approx(1.0, abs=1e-3)
    assert odometry.pose.y == pytest.approx(0.0) and odometry.pose.heading == pytest.approx(0.0)
    odometry.rebase()  # a gap: the counters jumped (a reset robot), the pose stays
    odometry.update(12, 30000)
    assert odometry.pose.x == pytest.approx(1.0, abs=1e-3)


def test_odometry_of_a_spin_and_an_arc() -> None:
    odometry = oi.EncoderOdometry()
    odometry.update(0, 0)
    quarter = math.pi / 2 * oi.WHEEL_BASE / 2 / oi.METRES_PER_COUNT  # each wheel, a quarter turn
    odometry.update(-round(quarter), round(quarter))
    assert odometry.pose.heading == pytest.approx(math.pi / 2, abs=2e-3)
    assert math.hypot(odometry.pose.x, odometry.pose.y) == pytest.approx(0.0, abs=1e-9)
    # a half circle of radius 1 m to the left, in 100 readings
    arc = oi.EncoderOdometry()
    arc.update(0, 0)
    for k in range(1, 101):
        left = (1 - oi.WHEEL_BASE / 2) * math.pi * k / 100 / oi.METRES_PER_COUNT
        right = (1 + oi.WHEEL_BASE / 2) * math.pi * k / 100 / oi.METRES_PER_COUNT
        arc.update(round(left) % 65536, round(right) % 65536)
    assert arc.pose.x == pytest.approx(0.0, abs=0.01)
    assert arc.pose.y == pytest.approx(2.0, abs=0.01)


@FUZZ
@given(st.fixed_dictionaries({i: st.integers(-40000, 70000) for i in IDS}))
def test_the_one_unpack_layout_reads_what_the_general_parser_reads(values: dict[int, int]) -> None:
    frame = oi.encode_stream_frame(IDS, values)
    (fast,) = oi.StreamDecoder(IDS).feed(frame)
    (general,) = oi.StreamDecoder().feed(frame)
    assert fast.values == general.values
    assert fast.values[43] == values[43] % 65536
