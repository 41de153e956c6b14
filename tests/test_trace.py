"""Traces, replay and figures (issue 5): a real run of experiment 1 on the real
simulator in virtual time, written, read back, replayed and drawn."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
from collections.abc import Sequence
from pathlib import Path

import pytest

from commanding_sensors import Server, World, clock
from commanding_sensors.__main__ import main as cli
from commanding_sensors.clients import Navigator
from commanding_sensors.description import load_description
from commanding_sensors.frames import Reactor
from commanding_sensors.robot import BumperState
from commanding_sensors.sensing import SensorHub
from commanding_sensors.server import Decision, Notice
from commanding_sensors.tooling.replay import ReplayRobot
from commanding_sensors.tooling.runner import Experiment, RunResult, parse_robot, run_sync
from commanding_sensors.tooling.trace import (
    TRACE_VERSION,
    AnyRecord,
    Trace,
    TraceEnd,
    TraceError,
    read_trace,
    write_trace,
)
from examples.experiment1 import EXPERIMENT
from examples.experiment2 import EXPERIMENT as EXPERIMENT2

# A navigator alone in experiment 2's room drives straight into the wall between
# the start and the goal: a real bumper contact, about 13 s in.
BUMP = Experiment(
    name="bump",
    title="a navigator alone drives into a wall",
    world=EXPERIMENT2.world,
    clients=lambda world: [Navigator()],
    duration=20.0,
)


@pytest.fixture(scope="module")
def short_run() -> RunResult:
    return run_sync(EXPERIMENT, seed=3, duration=40.0)


@pytest.fixture(scope="module")
def bump_run() -> RunResult:
    return run_sync(BUMP, seed=2)


def _end(run: RunResult) -> TraceEnd:
    return TraceEnd(time=run.sim_seconds, reason="duration")


@pytest.fixture
def trace_file(short_run: RunResult, tmp_path: Path) -> Path:
    trace = short_run.trace
    return write_trace(tmp_path / "run.jsonl", trace.header, trace.records, end=_end(short_run))


def test_a_trace_round_trips_every_record(short_run: RunResult, trace_file: Path) -> None:
    loaded = read_trace(trace_file)
    assert loaded.header == short_run.trace.header
    assert loaded.header.version == TRACE_VERSION and loaded.header.seed == 3
    assert loaded.records == short_run.trace.records
    assert loaded.complete and loaded.end == _end(short_run)
    assert trace_file.read_text().splitlines()[-1].startswith('{"kind":"end"')
    kinds = {r.kind for r in loaded.records}
    assert {"verdict", "decision", "notice", "pose", "sonar", "state", "bumpers"} <= kinds
    # Sonar scans keep 'no echo' as infinity through JSON.
    assert any(any(r == float("inf") for r in s.ranges) for s in loaded.of_kind("sonar"))


def test_a_corrupt_line_names_its_number_and_keeps_the_lines_before(trace_file: Path) -> None:
    lines = trace_file.read_text().splitlines()
    lines[10] = lines[10][:25]  # a line cut in the middle
    trace_file.write_text("\n".join(lines) + "\n")
    with pytest.raises(TraceError, match="line 11: not valid JSON") as caught:
        read_trace(trace_file)
    assert caught.value.line == 11
    assert caught.value.trace is not None and len(caught.value.trace.records) == 9
    assert not caught.value.trace.complete


def test_a_trace_cut_between_lines_loads_but_is_not_complete(trace_file: Path) -> None:
    lines = trace_file.read_text().splitlines(keepends=True)
    trace_file.write_text("".join(lines[:200]))
    loaded = read_trace(trace_file)
    assert len(loaded.records) == 199
    assert not loaded.complete and loaded.end is None


def test_a_record_after_the_end_record_is_refused(trace_file: Path) -> None:
    lines = trace_file.read_text().splitlines()
    trace_file.write_text("\n".join([*lines, lines[1]]) + "\n")
    with pytest.raises(
        TraceError, match=f"line {len(lines) + 1}: a record after the end"
    ) as caught:
        read_trace(trace_file)
    assert caught.value.trace is not None and caught.value.trace.complete


def test_a_binary_file_is_not_a_text_trace(tmp_path: Path) -> None:
    path = tmp_path / "figure.png"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
    with pytest.raises(TraceError, match="line 1: not a text trace") as caught:
        read_trace(path)
    assert caught.value.line == 1 and caught.value.trace is None


def test_a_record_with_a_bad_field_names_line_and_field(trace_file: Path) -> None:
    lines = trace_file.read_text().splitlines()
    record = json.loads(lines[5])
    record["time"] = "soon"
    lines[5] = json.dumps(record)
    trace_file.write_text("\n".join(lines) + "\n")
    with pytest.raises(TraceError, match=r"line 6: not a valid record: .*time"):
        read_trace(trace_file)


def test_a_trace_without_a_header_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "headless.jsonl"
    path.write_text('{"kind": "notice", "time": 0.0, "event": "start"}\n')
    with pytest.raises(TraceError, match="line 1: the first record is not a header"):
        read_trace(path)


def _decisions_before(trace: Trace, end: float) -> list[tuple[object, ...]]:
    return [
        (
            d.winner.client if d.winner else None,
            str(d.winner.command) if d.winner else None,
            d.outcome,
            tuple((s.client, str(s.command)) for s in d.losers),
        )
        for d in trace.decisions
        if d.time < end
    ]


def test_replaying_a_trace_through_the_same_clients_makes_the_same_decisions(
    short_run: RunResult,
) -> None:
    trace = short_run.trace
    assert trace.header.world is not None
    world = trace.header.world

    async def replay() -> list[Decision]:
        robot = ReplayRobot(trace)
        async with Server(robot, seed=trace.header.seed) as server:
            stream = server.subscribe()
            async with SensorHub(server) as hub:
                for reactor in EXPERIMENT.clients(World(world), load_description("labmate")):
                    hub.attach(reactor)
                await asyncio.sleep(short_run.sim_seconds)
        return [r async for r in stream if isinstance(r, Decision)]

    replayed = Trace(trace.header, clock.run(replay()))
    end = short_run.sim_seconds - 0.5  # the last half second: shutdown, not decisions
    original = _decisions_before(trace, end)
    assert len(original) > 50
    assert _decisions_before(replayed, end) == original


def _events(records: Sequence[object], end: float) -> list[tuple[object, ...]]:
    return [
        (round(r.time, 6), r.event, r.client, r.detail)
        for r in records
        if isinstance(r, Notice) and r.time < end
    ]


def test_the_bumpers_are_traced_when_they_change_and_replayed_as_a_state(
    bump_run: RunResult,
) -> None:
    trace = bump_run.trace
    bumpers: list[BumperState] = trace.of_kind("bumpers")
    # The watch reads them 50 times a second; only the changes are kept: the first
    # reading (clear), then the contact.
    assert 2 <= len(bumpers) <= 5 and not bumpers[0].any and bumpers[-1].any
    assert all(a.pressed != b.pressed for a, b in itertools.pairwise(bumpers))
    contact = next(b.time for b in bumpers if b.any)
    assert 5.0 < contact < bump_run.sim_seconds - 2.0
    assert trace.of_kind("collision")

    async def read_at(times: list[float]) -> list[BumperState]:
        robot, loop, seen = ReplayRobot(trace), asyncio.get_running_loop(), []
        for when in times:
            await asyncio.sleep(when - loop.time())
            seen.append(await robot.read_bumpers())
            seen.append(await robot.read_bumpers())  # a state: asking again changes nothing
        return seen

    times = [0.5, contact - 0.01, contact, contact + 1.0, bump_run.sim_seconds + 5.0]
    seen = clock.run(read_at(times))
    assert [b.any for b in seen] == [False, False, False, False, True, True, True, True, True, True]
    assert [b.time for b in seen[::2]] == pytest.approx(times)  # stamped when read
    assert seen[4].pressed == next(b.pressed for b in bumpers if b.any)


async def _replayed(trace: Trace, clients: Sequence[Reactor], seconds: float) -> list[AnyRecord]:
    """What the server says when ``clients`` are given ``trace``'s readings."""
    async with contextlib.AsyncExitStack() as stack:
        server = await stack.enter_async_context(Server(ReplayRobot(trace), seed=trace.header.seed))
        stream = server.subscribe()
        hub = await stack.enter_async_context(SensorHub(server))
        for reactor in clients:
            hub.attach(reactor)
        await asyncio.sleep(seconds)
    return [record async for record in stream]


def test_replaying_a_run_with_a_contact_makes_the_same_decisions_and_exits(
    bump_run: RunResult,
) -> None:
    trace = bump_run.trace
    spec = trace.header.world
    assert spec is not None
    replayed = clock.run(_replayed(trace, BUMP.clients(World(spec)), bump_run.sim_seconds))
    end = bump_run.sim_seconds - 0.5
    original = _events(trace.records, end)
    assert any(event == "emergency" for _, event, _, _ in original)  # the bumpers' exit
    assert _events(replayed, end) == original
    assert _decisions_before(Trace(trace.header, replayed), end) == _decisions_before(trace, end)


def test_the_figure_is_redrawn_from_the_trace_alone(trace_file: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    figure = tmp_path / "again.png"
    assert cli(["replay", str(trace_file), "--plot", str(figure)]) == 0
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert figure.stat().st_size > 20_000  # walls, paths and echoes, not an empty canvas


def test_replay_of_a_trace_cut_mid_line_draws_the_lines_before_it(
    trace_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    lines = trace_file.read_text().splitlines(keepends=True)
    trace_file.write_text("".join(lines[:300]) + lines[300][:40])  # cut in line 301
    figure = tmp_path / "partial.png"
    assert cli(["replay", str(trace_file), "--plot", str(figure)]) == 1
    err = capsys.readouterr().err
    assert "warning:" in err and "line 301: not valid JSON" in err
    assert "299 records before it" in err
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_replay_of_a_trace_without_its_end_warns_it_is_partial(
    short_run: RunResult, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    path = write_trace(tmp_path / "cut.jsonl", short_run.trace.header, short_run.trace.records)
    figure = tmp_path / "cut.png"
    assert cli(["replay", str(path), "--plot", str(figure)]) == 1
    assert "warning:" in capsys.readouterr().err.replace("\n", " ")
    assert figure.exists()


def test_replay_of_a_trace_with_no_header_or_no_text_loads_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    headless = tmp_path / "headless.jsonl"
    headless.write_text('{"kind": "notice", "ti\n')
    binary = tmp_path / "some.png"
    binary.write_bytes(bytes(range(256)))
    assert cli(["replay", str(headless)]) == 2
    assert cli(["replay", str(binary)]) == 2
    err = capsys.readouterr().err
    assert "headless.jsonl, line 1: not valid JSON" in err
    assert "some.png, line 1: not a text trace" in err and "Traceback" not in err
    assert binary.read_bytes() == bytes(range(256))  # not overwritten by a figure


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("sim", ("sim", None, 0)),
        ("serial:/dev/ttyUSB0", ("serial", "/dev/ttyUSB0", 9600)),
        ("serial:socket://localhost:7777@115200", ("serial", "socket://localhost:7777", 115200)),
    ],
)
def test_robot_specs_parse(spec: str, expected: tuple[str, str | None, int]) -> None:
    assert parse_robot(spec) == expected


@pytest.mark.parametrize("spec", ["simulator", "serial:", "serial:/dev/x@fast"])
def test_bad_robot_specs_name_the_option(spec: str) -> None:
    with pytest.raises(ValueError, match="--robot"):
        parse_robot(spec)
