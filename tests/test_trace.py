"""Traces, replay and figures (issue 5): a real run of experiment 1 on the real
simulator in virtual time, written, read back, replayed and drawn."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import pytest

from commanding_sensors import Server, World, clock
from commanding_sensors.__main__ import main as cli
from commanding_sensors.replay import ReplayRobot
from commanding_sensors.runner import RunResult, parse_robot, run_sync
from commanding_sensors.sensing import SensorHub
from commanding_sensors.server import Decision
from commanding_sensors.trace import TRACE_VERSION, Trace, TraceError, read_trace, write_trace
from examples.experiment1 import EXPERIMENT


@pytest.fixture(scope="module")
def short_run() -> RunResult:
    return run_sync(EXPERIMENT, seed=3, duration=40.0)


@pytest.fixture
def trace_file(short_run: RunResult, tmp_path: Path) -> Path:
    return write_trace(tmp_path / "run.jsonl", short_run.trace.header, short_run.trace.records)


def test_a_trace_round_trips_every_record(short_run: RunResult, trace_file: Path) -> None:
    loaded = read_trace(trace_file)
    assert loaded.header == short_run.trace.header
    assert loaded.header.version == TRACE_VERSION and loaded.header.seed == 3
    assert loaded.records == short_run.trace.records
    kinds = {r.kind for r in loaded.records}  # type: ignore[attr-defined]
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

    async def replay() -> list[Decision]:
        robot = ReplayRobot(trace)
        async with Server(robot, seed=trace.header.seed) as server:
            stream = server.subscribe()
            async with SensorHub(server) as hub:
                for reactor in EXPERIMENT.clients(World(trace.header.world)):
                    hub.attach(reactor)
                await asyncio.sleep(short_run.sim_seconds)
        return [r async for r in stream if isinstance(r, Decision)]

    replayed = Trace(trace.header, clock.run(replay()))
    end = short_run.sim_seconds - 0.5  # the last half second: shutdown, not decisions
    original = _decisions_before(trace, end)
    assert len(original) > 50
    assert _decisions_before(replayed, end) == original


def test_the_figure_is_redrawn_from_the_trace_alone(trace_file: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    figure = tmp_path / "again.png"
    assert cli(["replay", str(trace_file), "--plot", str(figure)]) == 0
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert figure.stat().st_size > 20_000  # walls, paths and echoes, not an empty canvas


def test_replay_of_a_corrupt_trace_says_which_line(
    trace_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with trace_file.open("a") as out:
        out.write('{"kind": "sonar", "ti\n')
    assert cli(["replay", str(trace_file)]) == 2
    err = capsys.readouterr().err
    assert "not valid JSON" in err and "line" in err and "records before it loaded" in err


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
