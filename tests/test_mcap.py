"""MCAP traces (issue 15): real runs of the experiments on the real simulator in
virtual time, written as MCAP by the Foxglove SDK, read back with the ``mcap``
reader (its protobuf decoder for Foxglove's well-known schemas) and replayed."""

from __future__ import annotations

import asyncio
import gc
import itertools
import json
import math
from collections import Counter
from pathlib import Path
from typing import Any

import foxglove
import foxglove.messages as fm
import jsonschema
import pytest
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

from commanding_sensors import Server, World, clock
from commanding_sensors.__main__ import main as cli
from commanding_sensors.clients import Navigator
from commanding_sensors.description import load_description
from commanding_sensors.robot import SONAR_COUNT, Pose
from commanding_sensors.sensing import SensorHub
from commanding_sensors.server import Decision
from commanding_sensors.tooling.mcap_trace import (
    PATH_PIECE,
    PATH_POINTS,
    PATH_WHOLE,
    RECORD_PREFIX,
    TOPICS,
    McapTraceError,
    McapTraceWriter,
    _Path,
    read_mcap_trace,
    sensor_geometry,
    write_mcap_trace,
)
from commanding_sensors.tooling.replay import ReplayRobot
from commanding_sensors.tooling.runner import Experiment, RunResult, main, run_sync
from commanding_sensors.tooling.trace import Trace, TraceError, read_trace, write_trace
from examples.experiment1 import EXPERIMENT
from examples.experiment2 import EXPERIMENT as EXPERIMENT2

BUMP = Experiment(
    name="bump",
    title="a navigator alone drives into a wall",
    world=EXPERIMENT2.world,
    clients=lambda world: [Navigator()],
    duration=20.0,
)
"""A real bumper contact and collision (as in test_trace), for the bumpers' and
the collision's channels."""


@pytest.fixture(scope="module")
def short_run() -> RunResult:
    return run_sync(EXPERIMENT, seed=3, duration=40.0)


@pytest.fixture(scope="module")
def bump_run() -> RunResult:
    return run_sync(BUMP, seed=2)


def _write(run: RunResult, path: Path) -> Path:
    trace = run.trace
    return write_mcap_trace(path, trace.header, trace.records, end=trace.end)


@pytest.fixture
def mcap_file(short_run: RunResult, tmp_path: Path) -> Path:
    return _write(short_run, tmp_path / "run.mcap")


class JsonDecoder(McapDecoderFactory):
    """JSON messages as Foxglove reads them: ``JSON.parse``, which knows no
    ``Infinity``, so Python's ``json`` is told to refuse it too."""

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Any:
        return _strict_json if message_encoding == "json" else None


def _strict_json(data: bytes) -> Any:
    return json.loads(data, parse_constant=_no_constant)


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


class Read:
    """Everything in an MCAP file, through the ``mcap`` reader alone."""

    def __init__(self, path: Path) -> None:
        with path.open("rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory(), JsonDecoder()])
            summary = reader.get_summary()
            assert summary is not None and summary.statistics is not None
            self.schemas = {
                channel.topic: summary.schemas[channel.schema_id]
                for channel in summary.channels.values()
            }
            self.encodings = {c.topic: c.message_encoding for c in summary.channels.values()}
            self.messages: list[tuple[str, int, Any]] = [
                (channel.topic, message.log_time, decoded)
                for _, channel, message, decoded in reader.iter_decoded_messages(
                    log_time_order=False
                )
            ]
            counts = summary.statistics.channel_message_counts
            self.statistics = {c.topic: counts[i] for i, c in summary.channels.items()}

    def on(self, topic: str) -> list[Any]:
        return [decoded for t, _, decoded in self.messages if t == topic]

    @property
    def counts(self) -> Counter[str]:
        return Counter(topic for topic, _, _ in self.messages)


def _expected_counts(trace: Trace, pieces: int, wholes: int) -> dict[str, int]:
    kinds = Counter(r.kind for r in trace.records)
    logged = kinds["verdict"] + kinds["decision"] + kinds["notice"] + kinds["collision"]
    control = sum(1 for n in trace.of_kind("notice") if n.event in ("control", "idle", "stop"))
    records = {RECORD_PREFIX + kind: n for kind, n in kinds.items()}
    return {
        **records,
        RECORD_PREFIX + "header": 1,
        RECORD_PREFIX + "end": 1,
        "/sonar": kinds["sonar"],
        "/infrared": kinds["infrared"],
        "/bumpers": kinds["bumpers"],
        "/log": logged + 1,  # and the end
        "/control": control,
        # a transform per pose and per state, and the odometry's origin with the
        # world at the start and with every recent part of the paths
        "/tf": kinds["pose"] + kinds["state"] + 1 + pieces,
        "/world": 1 + pieces,
        "/paths/recent": pieces,
        "/paths": wholes,
    }


def test_every_record_reads_back_the_same(short_run: RunResult, mcap_file: Path) -> None:
    loaded = read_mcap_trace(mcap_file)
    assert loaded.header == short_run.trace.header
    assert loaded.records == short_run.trace.records
    assert loaded.complete and loaded.end == short_run.trace.end
    # 'no echo' is infinity again, after being null in the JSON that Foxglove reads
    assert any(math.inf in s.ranges for s in loaded.of_kind("sonar"))


@pytest.mark.parametrize("which", ["short_run", "bump_run"])
def test_channels_schemas_and_counts_are_what_the_run_produced(
    which: str, request: pytest.FixtureRequest, tmp_path: Path
) -> None:
    run: RunResult = request.getfixturevalue(which)
    read = Read(_write(run, tmp_path / "run.mcap"))
    pieces, wholes = read.counts["/paths/recent"], read.counts["/paths"]
    assert run.sim_seconds / PATH_PIECE - 2 <= pieces <= run.sim_seconds / PATH_PIECE + 2
    assert run.sim_seconds / PATH_WHOLE <= wholes <= run.sim_seconds / PATH_WHOLE + 2
    expected = _expected_counts(run.trace, pieces, wholes)
    assert dict(read.counts) == expected
    assert read.statistics == expected  # the file's own summary agrees
    assert set(TOPICS) <= set(read.schemas)
    for topic, schema in read.schemas.items():
        if topic.startswith(RECORD_PREFIX) or topic == "/control":
            assert read.encodings[topic] == "json" and schema.encoding == "jsonschema"
            jsonschema.Draft202012Validator.check_schema(json.loads(schema.data))
        else:  # Foxglove's well-known schemas, which the protobuf decoder has read
            assert read.encodings[topic] == "protobuf" and schema.encoding == "protobuf"
            assert schema.name.startswith("foxglove.") and schema.data
    assert read.schemas["/sonar"].name == "foxglove.LaserScan"
    assert read.schemas["/tf"].name == "foxglove.FrameTransforms"
    assert read.schemas["/world"].name == "foxglove.SceneUpdate"
    assert read.schemas["/log"].name == "foxglove.Log"
    assert read.schemas[RECORD_PREFIX + "verdict"].name == "Verdict"


def test_every_json_message_is_valid_against_its_channels_schema(mcap_file: Path) -> None:
    read = Read(mcap_file)
    validators = {
        topic: jsonschema.Draft202012Validator(json.loads(schema.data))
        for topic, schema in read.schemas.items()
        if schema.encoding == "jsonschema"
    }
    checked: Counter[str] = Counter()
    for topic, _, decoded in read.messages:
        if topic in validators:
            validators[topic].validate(decoded)
            checked[topic] += 1
    assert checked[RECORD_PREFIX + "sonar"] > 50 and checked["/control"] > 0
    assert any(None in m["ranges"] for m in read.on(RECORD_PREFIX + "sonar"))  # no echo


def test_timestamps_are_robot_time_and_never_go_back(short_run: RunResult, mcap_file: Path) -> None:
    read = Read(mcap_file)
    times = [log_time for _, log_time, _ in read.messages]
    assert all(a <= b for a, b in itertools.pairwise(times))  # in file order, every channel
    assert short_run.trace.end is not None
    assert 0 <= times[0] and times[-1] == round(short_run.trace.end.time * 1e9)
    # the message's own stamps are the log times, in robot seconds
    for scan, (_, log_time, _) in zip(
        read.on("/sonar"), [m for m in read.messages if m[0] == "/sonar"], strict=True
    ):
        assert scan.timestamp.seconds * 10**9 + scan.timestamp.nanos == log_time
    sonar = short_run.trace.of_kind("sonar")
    assert [m.timestamp.ToNanoseconds() for m in read.on("/sonar")] == [
        round(s.time * 1e9) for s in sonar
    ]


def test_the_views_show_the_world_the_frames_the_scans_and_the_log(
    short_run: RunResult, mcap_file: Path
) -> None:
    read = Read(mcap_file)
    trace = short_run.trace
    world = read.on("/world")[0].entities[0]
    assert world.frame_id == "world" and world.id == "world"
    assert trace.header.world is not None
    segments = World(trace.header.world).segments
    assert len(world.lines[0].points) == 2 * len(segments.a)  # every wall, a line each
    labels = [t.text for t in world.texts]
    assert "start" in labels and any("door" in t for t in labels)
    # the frames: the truth, the odometry's origin (the start), the odometry
    frames = [t for m in read.on("/tf") for t in m.transforms]
    robot = [t for t in frames if t.child_frame_id == "robot"]
    odometry = [t for t in frames if t.child_frame_id == "odometry"]
    origin = [t for t in frames if t.child_frame_id == "odom"]
    poses, states = trace.of_kind("pose"), trace.of_kind("state")
    assert len(robot) == len(poses) and len(odometry) == len(states)
    assert {t.parent_frame_id for t in robot} == {"world"}
    assert {t.parent_frame_id for t in odometry} == {"odom"}
    assert origin and {t.parent_frame_id for t in origin} == {"world"}
    assert origin[0].translation.x == pytest.approx(World(trace.header.world).start.x)
    for transform, pose in zip(robot, poses, strict=True):
        assert transform.translation.x == pytest.approx(pose.true_pose.x)
        heading = 2 * math.atan2(transform.rotation.z, transform.rotation.w)
        assert math.remainder(heading - pose.true_pose.heading, math.tau) == pytest.approx(0)
    assert odometry[-1].translation.y == pytest.approx(states[-1].pose.y)
    # the sonar ring from the robot frame, ranges from its centre, no echo infinite
    scans, sonar = read.on("/sonar"), trace.of_kind("sonar")
    bearings, _, offsets = sensor_geometry().sonar
    assert offsets is not None  # the LABMATE's ring: one range a sonar
    assert scans[0].frame_id == "robot" and len(scans[0].ranges) == SONAR_COUNT
    assert (scans[0].start_angle, scans[0].end_angle) == pytest.approx((bearings[0], bearings[-1]))
    for scan, record in zip(scans, sonar, strict=True):
        for drawn, r, offset in zip(scan.ranges, record.ranges, offsets, strict=True):
            assert drawn == r + offset
    # the log in the paper's words
    lines = [m.message for m in read.on("/log")]
    verdict = trace.verdicts[0]
    assert verdict.log_line() in lines
    assert any(line.startswith("Accepted ") and " from " in line for line in lines)
    assert any(line.startswith("Decision ") for line in lines)
    assert lines[-1].startswith("Run ended at")
    # who had control, plottable
    control = read.on("/control")
    ids = {c.name: c.id for c in trace.header.clients}
    assert {c["client_id"] for c in control} <= {0, *ids.values()}
    assert any(c["client"] in ids and c["client_id"] == ids[c["client"]] for c in control)
    # the robot's state, plottable fields
    state = read.on(RECORD_PREFIX + "state")[5]
    assert isinstance(state["linear"], float) and state["motion"] in (
        "forward",
        "backward",
        "rotating",
        "stopped",
    )


def _path(scenes: list[Any], name: str) -> list[tuple[float, float]]:
    """The points of the path ``name`` in the last of ``scenes`` that has it."""
    for scene in reversed(scenes):
        for entity in scene.entities:
            if entity.id.startswith(f"{name}-path"):
                return [(p.x, p.y) for p in entity.lines[0].points]
    return []


def test_the_paths_are_whole_in_the_last_message_of_each_path_topic_at_any_time(
    short_run: RunResult, mcap_file: Path
) -> None:
    """What a viewer shows after a jump in time: the last message of ``/paths``
    and of ``/paths/recent`` before it, which together are the path so far."""
    read = Read(mcap_file)
    trace = short_run.trace
    true = [(p.true_pose.x, p.true_pose.y) for p in trace.of_kind("pose")]
    odometry = [(s.pose.x, s.pose.y) for s in trace.of_kind("state")]
    assert _path(read.on("/paths"), "true") == true  # at the end: all of it
    assert _path(read.on("/paths"), "odometry") == odometry
    pose_ns = [round(p.time * 1e9) for p in trace.of_kind("pose")]
    for when in (7.0, 21.0, 33.0):  # before, just after, and well after a whole one
        ns = round(when * 1e9)
        wholes = [m for t, m in _timed(read, "/paths") if t <= ns]
        recents = [m for t, m in _timed(read, "/paths/recent") if t <= ns]
        shown = _path(wholes, "true")
        shown += _path(recents, "true")[1 if shown else 0 :]  # it goes on from the whole
        sent = max(t for t, _ in _timed(read, "/paths/recent") if t <= ns)
        assert shown == true[: len(shown)]  # the path, in order, from its start
        assert len(shown) >= sum(t < sent for t in pose_ns)  # all of it, up to then


def _timed(read: Read, topic: str) -> list[tuple[int, Any]]:
    return [(t, m) for top, t, m in read.messages if top == topic]


def test_a_long_path_is_thinned_to_a_bounded_message() -> None:
    path = _Path("true", "world", (0.0, 0.0, 1.0), fm.Pose())
    added = []
    for i in range(3 * PATH_POINTS):
        path.add(Pose(float(i), 0.0, 0.0))
        added.append(path.recent[-1])
        if i % 100 == 99:
            path.consolidate()
    assert PATH_POINTS // 2 <= len(path.whole) <= PATH_POINTS
    order = {id(p): i for i, p in enumerate(added)}
    kept = [order[id(p)] for p in path.whole]
    assert kept == sorted(kept) and kept[-1] == len(added) - 1  # in order, the last kept
    assert path.entity(fm.Timestamp(0, 0), whole=True).encode()  # a message Foxglove reads


def test_a_contact_shows_on_the_bumpers_and_in_the_log(bump_run: RunResult, tmp_path: Path) -> None:
    read = Read(_write(bump_run, tmp_path / "bump.mcap"))
    scenes = read.on("/bumpers")
    pressed = [b.pressed for b in bump_run.trace.of_kind("bumpers")]
    red = [
        [cube.color.r > 0.8 for cube in scene.entities[0].cubes[1:]]  # the body first
        for scene in scenes
    ]
    assert red == [list(p) for p in pressed] and any(any(p) for p in pressed)
    assert all(s.entities[0].frame_id == "robot" for s in scenes)
    assert "goal" in [t.text for t in read.on("/world")[0].entities[0].texts]
    lines = [m.message for m in read.on("/log")]
    assert any(line.startswith("Collision with") for line in lines)
    assert any(line.startswith("Emergency exit bumpers") for line in lines)


def test_a_serial_robot_has_no_truth_and_its_robot_frame_is_the_odometry(
    short_run: RunResult, tmp_path: Path
) -> None:
    trace = short_run.trace
    header = trace.header.model_copy(update={"robot": "serial:/dev/ttyUSB0"})
    records = [r for r in trace.records if r.kind not in ("pose", "collision", "placed")]
    path = write_mcap_trace(tmp_path / "serial.mcap", header, records, end=trace.end)
    read = Read(path)
    states = trace.of_kind("state")
    frames = [t for t in read.on("/tf") if len(t.transforms) == 2]
    assert len(frames) == len(states)
    _, robot = frames[-1].transforms
    assert (robot.parent_frame_id, robot.child_frame_id) == ("odom", "robot")
    assert robot.translation.x == pytest.approx(states[-1].pose.x)
    assert read_mcap_trace(path).records == records


def _decisions(trace: Trace, end: float) -> list[tuple[object, ...]]:
    return [
        (
            round(d.time, 6),
            d.winner.client if d.winner else None,
            str(d.winner.command) if d.winner else None,
            d.outcome,
            tuple((s.client, str(s.command)) for s in d.losers),
        )
        for d in trace.decisions
        if d.time < end
    ]


def _replay(trace: Trace, seconds: float) -> list[Decision]:
    assert trace.header.world is not None
    world = World(trace.header.world)

    async def replay() -> list[Decision]:
        async with Server(ReplayRobot(trace), seed=trace.header.seed) as server:
            stream = server.subscribe()
            async with SensorHub(server) as hub:
                for reactor in EXPERIMENT.clients(world, load_description("labmate")):
                    hub.attach(reactor)
                await asyncio.sleep(seconds)
        return [r async for r in stream if isinstance(r, Decision)]

    return clock.run(replay())


def test_replaying_an_mcap_trace_makes_the_decisions_the_json_lines_trace_makes(
    short_run: RunResult, mcap_file: Path, tmp_path: Path
) -> None:
    trace = short_run.trace
    jsonl = write_trace(tmp_path / "run.jsonl", trace.header, trace.records, end=trace.end)
    from_mcap = read_mcap_trace(mcap_file)
    from_jsonl = read_trace(jsonl)
    end = short_run.sim_seconds - 0.5  # the last half second: shutdown, not decisions
    replayed_mcap = Trace(trace.header, _replay(from_mcap, short_run.sim_seconds))
    replayed_jsonl = Trace(trace.header, _replay(from_jsonl, short_run.sim_seconds))
    assert len(_decisions(trace, end)) > 50
    assert _decisions(replayed_mcap, end) == _decisions(replayed_jsonl, end)
    assert _decisions(replayed_mcap, end) == _decisions(trace, end)


def test_a_truncated_file_reads_up_to_its_last_complete_chunk(
    short_run: RunResult, tmp_path: Path
) -> None:
    mcap_file = tmp_path / "small-chunks.mcap"
    with McapTraceWriter(mcap_file, short_run.trace.header, chunk_size=32 * 1024) as writer:
        for record in short_run.trace.records:
            writer.write(record)
    data = mcap_file.read_bytes()
    kept = []
    for fraction in (0.3, 0.6, 0.9):
        mcap_file.write_bytes(data[: int(len(data) * fraction)])
        with pytest.raises(McapTraceError, match="cut short after") as caught:
            read_mcap_trace(mcap_file)
        partial = caught.value.trace
        assert isinstance(caught.value, TraceError)  # what replay already handles
        assert partial is not None and not partial.complete
        assert partial.header == short_run.trace.header
        n = len(partial.records)
        assert n > 0 and partial.records == short_run.trace.records[:n]
        kept.append(n)
    assert kept == sorted(kept) and kept[0] < kept[-1]  # more file, more chunks


def test_a_killed_writer_leaves_what_it_flushed(short_run: RunResult, tmp_path: Path) -> None:
    """A run killed mid-way: the chunks flushed before are a readable prefix."""
    path = tmp_path / "killed.mcap"
    trace = short_run.trace
    writer = McapTraceWriter(path, trace.header, flush_every=0.0)
    half = len(trace.records) // 2
    for record in trace.records[:half]:
        writer.write(record)
    writer.flush()
    flushed = path.read_bytes()  # what a kill right now would leave
    writer.close()
    path.write_bytes(flushed)
    with pytest.raises(McapTraceError, match="cut short") as caught:
        read_mcap_trace(path)
    assert caught.value.trace is not None
    assert caught.value.trace.records == trace.records[:half]


def test_replay_of_an_mcap_trace_draws_and_exits_as_for_json_lines(
    mcap_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    figure = tmp_path / "again.png"
    assert cli(["replay", str(mcap_file), "--plot", str(figure)]) == 0
    out = capsys.readouterr().out
    assert "experiment1, seed 3" in out and "verdict" in out
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = mcap_file.read_bytes()
    mcap_file.write_bytes(data[: len(data) // 2])
    assert cli(["replay", str(mcap_file), "--plot", str(figure)]) == 1
    err = capsys.readouterr().err
    assert "warning:" in err and "cut short after" in err and "Traceback" not in err
    mcap_file.write_bytes(data[:40])  # not even a header's chunk
    assert cli(["replay", str(mcap_file), "--plot", str(figure)]) == 2
    assert "cut short" in capsys.readouterr().err


def test_an_experiment_writes_mcap_for_a_mcap_path(tmp_path: Path) -> None:
    trace = tmp_path / "run.mcap"
    status = main(
        EXPERIMENT,
        ["--seed", "1", "--duration", "10", "--quiet", "--trace", str(trace), "--plot",
         str(tmp_path / "run.png")]
    )  # fmt: skip
    assert status in (0, 1)  # ten seconds do not get it through the hallway
    loaded = read_mcap_trace(trace)
    assert loaded.complete and loaded.header.experiment == "experiment1"
    assert loaded.of_kind("sonar")


def test_live_needs_real_time(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(EXPERIMENT, ["--live", "--quiet"]) == 2
    assert "--realtime" in capsys.readouterr().err


def test_writing_many_traces_keeps_no_channel_alive(short_run: RunResult, tmp_path: Path) -> None:
    """Bounded memory in a long-lived process (a campaign writing a trace a run)."""

    def channels() -> int:
        gc.collect()
        return sum(isinstance(o, foxglove.Channel) for o in gc.get_objects())

    trace = short_run.trace
    before = channels()
    for i in range(10):
        write_mcap_trace(tmp_path / f"{i}.mcap", trace.header, trace.records[:50], end=trace.end)
    assert channels() == before


def test_a_file_that_is_not_mcap_loads_nothing_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for name, data in (("text.mcap", b"hello, not MCAP"), ("empty.mcap", b"")):
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(McapTraceError, match="not an MCAP file") as caught:
            read_mcap_trace(path)
        assert caught.value.trace is None
        assert cli(["replay", str(path)]) == 2
        assert "not an MCAP file" in capsys.readouterr().err
        assert path.read_bytes() == data  # not overwritten by anything


def test_a_p3dx_runs_scan_shows_its_sixteen_sonars_where_its_description_puts_them(
    tmp_path: Path,
) -> None:
    """The P3-DX's sonars are no evenly spaced ring around the centre: each echo is
    drawn at its end point (the sonar's place plus its range along its bearing)."""
    run = run_sync(EXPERIMENT, seed=1, duration=5.0, model="p3dx")
    description = load_description("p3dx")
    scans = Read(_write(run, tmp_path / "p3dx.mcap")).on("/sonar")
    records = run.trace.of_kind("sonar")
    assert scans and len(scans) == len(records)
    step = math.tau / len(scans[0].ranges)
    for scan, record in zip(scans, records, strict=True):
        drawn = {
            i: r for i, r in enumerate(scan.ranges) if not math.isnan(r) and not math.isinf(r)
        }
        ends = [
            (s.x + r * math.cos(s.bearing), s.y + r * math.sin(s.bearing))
            for s, r in zip(description.sonars, record.ranges, strict=True)
            if math.isfinite(r)
        ]
        assert len(description.sonars) == 16 and len(drawn) == len(ends)
        for x, y in ends:
            slot = round((math.atan2(y, x) + math.pi) / step) % len(scan.ranges)
            assert drawn[slot] == pytest.approx(math.hypot(x, y))
