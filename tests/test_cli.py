"""The runners' command lines (issue 14): bad input refused at the door in one line
with exit status 2, output paths checked before the run, the trace written as the
run goes (and kept by SIGTERM and by a crash), --world and --client, replay's
refusals.  Real runs of the real simulator in virtual time, kept short."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

from commanding_sensors.__main__ import main as cli
from commanding_sensors.frames import Reactor
from commanding_sensors.robot import Pose
from commanding_sensors.tooling.runner import (
    OutputError,
    figure_path,
    plan_outputs,
    prepare_output,
    run_sync,
)
from commanding_sensors.tooling.trace import read_trace
from examples import campaign, experiment1, experiment2, experiment3, supervisor
from examples.experiment1 import EXPERIMENT

ROOT = Path(__file__).resolve().parent.parent


def _refused(
    argv: list[str],
    capsys: pytest.CaptureFixture[str],
    main: Callable[[list[str]], int] | None = None,
) -> str:
    """Run a command line (experiment 1's by default); it must exit 2 with one
    line on stderr."""
    with pytest.raises(SystemExit) as stopped:
        raise SystemExit(experiment1.main(EXPERIMENT, argv) if main is None else main(argv))
    err = capsys.readouterr().err
    assert stopped.value.code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["--seed", "-1"], "--seed: -1"),
        (["--seed", "x"], "--seed: 'x' is not a whole number"),
        (["--duration", "nan"], "--duration: 'nan'"),
        (["--duration", "0"], "--duration: '0'"),
        (["--robot", "serial:/nonexistent"], "the port /nonexistent does not exist"),
        (["--robot", "usb"], "is neither 'sim'"),
        (["--plot", "x.xyz"], ".xyz is not a figure format"),
        (["--trace", "x.png"], "a trace is written as .jsonl"),
        (["--plot", "/nonexistent/dir/x.png"], "the folder /nonexistent does not exist"),
        (["--world", "no/such/world.toml"], "cannot read"),
        (["--client", "no_such_module:Thing"], "cannot import no_such_module"),
        (["--client", "commanding_sensors.clients:Navigator:11"], "priority"),
        (["--client", "commanding_sensors.clients:Navigator", "speed=fast"], "params.speed"),
        (["--client", "commanding_sensors.clients:Navigator", "colour=1"], "params.colour"),
        (["--client", "commanding_sensors.robot:RobotLimits"], "did not make a client"),
    ],
)
def test_bad_input_is_refused_at_the_door_in_one_line(
    argv: list[str],
    says: str,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)  # nothing may be written, wherever one runs
    assert says in _refused(argv, capsys)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_the_other_runners_refuse_bad_numbers(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["--duration", "-1"], ["--duration", "0"], ["--duration", "nan"]):
        assert argv[0] in _refused(argv, capsys, supervisor.cli)
    assert "--seed: -1" in _refused(["--seed", "-1"], capsys, supervisor.cli)
    assert "--first: -1" in _refused(["--first", "-1"], capsys, campaign.main)
    assert "--seeds" in _refused(["--seeds", "0"], capsys, campaign.main)


def test_a_world_without_what_the_experiment_needs_is_refused(
    capsys: pytest.CaptureFixture[str],
) -> None:
    hallway = str(ROOT / "examples" / "worlds" / "hallway.toml")
    line = _refused(
        ["--world", hallway], capsys, lambda argv: experiment2.main(experiment2.EXPERIMENT, argv)
    )
    assert "needs a [goal]" in line


def test_a_robot_without_what_a_client_reads_is_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The door finder reads side sonars; the Create 2 has none: refused before the
    run, in one line that names the robot, not a client crashing mid-run."""
    monkeypatch.chdir(tmp_path)
    line = _refused(
        ["--model", "create2"], capsys, lambda argv: experiment3.main(experiment3.EXPERIMENT, argv)
    )
    assert "door finder" in line and "'create2' has no sonar" in line
    assert not (tmp_path / "out").exists()


def test_output_paths_are_resolved_and_checked(tmp_path: Path) -> None:
    assert figure_path(tmp_path / "myfig", "x.png") == tmp_path / "myfig.png"
    assert figure_path(f"{tmp_path}/figs/", "x.png") == tmp_path / "figs" / "x.png"
    assert figure_path(tmp_path, "x.png") == tmp_path / "x.png"
    with pytest.raises(OutputError, match="not a figure format"):
        figure_path("x.xyz", "x.png")
    # only the last folder level is made
    made = prepare_output(tmp_path / "new" / "t.jsonl", "trace")
    assert made.parent.is_dir()
    with pytest.raises(OutputError, match="does not exist"):
        prepare_output(tmp_path / "a" / "b" / "t.jsonl", "trace")
    assert not (tmp_path / "a").exists()
    with pytest.raises(OutputError, match="is a folder"):
        prepare_output(tmp_path / "new", "figure")
    # never an input, never the trace itself
    given = tmp_path / "given.png"
    with pytest.raises(OutputError, match="overwrite an input"):
        plan_outputs(None, given, tmp_path, "s", [given])
    with pytest.raises(OutputError, match="not a figure format"):
        plan_outputs(tmp_path / "t.jsonl", tmp_path / "t.jsonl", tmp_path, "s")
    trace, plot = plan_outputs(tmp_path / "t.jsonl", None, tmp_path / "unused", "s")
    assert (trace, plot) == (tmp_path / "t.jsonl", tmp_path / "t.png")
    assert not (tmp_path / "unused").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_an_unwritable_folder_is_refused_before_the_run(tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    with pytest.raises(OutputError, match="cannot be written"):
        prepare_output(locked / "t.jsonl", "trace")


def test_plot_without_a_suffix_writes_png_and_prints_the_path(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--duration", "3", "--quiet", "--trace", str(tmp_path / "t.jsonl")]
    status = experiment1.main(EXPERIMENT, [*argv, "--plot", str(tmp_path / "myfig")])
    out = capsys.readouterr().out
    assert status == 1  # 3 s is not the whole hallway
    pytest.importorskip("matplotlib")
    assert f"figure: {tmp_path / 'myfig.png'}" in out
    assert (tmp_path / "myfig.png").is_file()
    assert read_trace(tmp_path / "t.jsonl").complete


def test_replay_leaves_the_runs_own_figure_alone(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    trace = tmp_path / "t.jsonl"
    experiment1.main(EXPERIMENT, ["--duration", "3", "--quiet", "--trace", str(trace)])
    figure = tmp_path / "t.png"
    before = figure.read_bytes()
    assert cli(["replay", str(trace)]) == 0
    assert f"figure: {tmp_path / 't.replay.png'}" in capsys.readouterr().out
    assert figure.read_bytes() == before
    assert cli(["replay", str(trace), "--plot", str(trace)]) == 2  # not the trace itself


def _header_with(trace: Path, **change: object) -> None:
    lines = trace.read_text().splitlines()
    header = json.loads(lines[0])
    header.update(change)
    trace.write_text("\n".join([json.dumps(header), *lines[1:]]) + "\n")


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> Path:
    trace = tmp_path_factory.mktemp("run") / "t.jsonl"
    run_sync(EXPERIMENT, duration=3.0, trace=trace)
    return trace


@pytest.mark.parametrize("version", [0, -7, True, 2, 1.0])
def test_replay_refuses_other_trace_versions(
    written: Path, tmp_path: Path, version: object, capsys: pytest.CaptureFixture[str]
) -> None:
    trace = tmp_path / "t.jsonl"
    trace.write_text(written.read_text())
    _header_with(trace, version=version)
    assert cli(["replay", str(trace), "--plot", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert f"{trace}, line 1" in err and "version" in err


def test_deep_nesting_and_bad_bytes_give_the_documented_errors(
    written: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    trace = tmp_path / "t.jsonl"
    lines = written.read_text().splitlines()
    trace.write_text("\n".join([lines[0], "[" * 100_000 + "]" * 100_000, *lines[1:]]) + "\n")
    assert cli(["replay", str(trace), "--plot", str(tmp_path / "x.png")]) == 1  # partial
    assert f"{trace}, line 2: not " in capsys.readouterr().err
    trace.write_bytes(b"\xff\xfe\x00" + written.read_bytes())
    assert cli(["replay", str(trace)]) == 2
    assert f"{trace}, line 1: not a text trace" in capsys.readouterr().err
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")
    line = _refused(["--world", str(deep)], capsys)
    assert str(deep) in line and "nested too deeply" in line
    deep.write_bytes(b"\xff world")
    assert str(deep) in _refused(["--world", str(deep)], capsys)


def test_the_trace_is_written_as_the_run_goes_and_a_crash_keeps_it(tmp_path: Path) -> None:
    class Crash(RuntimeError):
        pass

    def crash(pose: Pose, reactors: Sequence[Reactor]) -> bool:
        if read_trace_lines(trace) > 100:  # the trace is on disk while the run goes
            raise Crash("the runner's own code failed")
        return False

    trace = tmp_path / "t.jsonl"
    crashing = dataclasses.replace(EXPERIMENT, finished=crash)
    with pytest.raises(ExceptionGroup) as caught:  # out of the run's task group
        run_sync(crashing, duration=60.0, trace=trace)
    assert caught.group_contains(Crash)
    kept = read_trace(trace)
    assert kept.end is not None and kept.end.reason == "error"
    assert kept.of_kind("sonar") and kept.of_kind("pose") and kept.verdicts


def read_trace_lines(path: Path) -> int:
    return len(path.read_bytes().splitlines()) if path.exists() else 0


def test_sigterm_stops_a_run_like_ctrl_c_and_keeps_its_trace(tmp_path: Path) -> None:
    trace = tmp_path / "t.jsonl"
    argv = ["--realtime", "--quiet", "--duration", "120", "--trace", str(trace)]
    runner = subprocess.Popen(
        [sys.executable, "-m", "examples.experiment1", *argv],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        waited = 0.0
        while read_trace_lines(trace) < 20 and waited < 120:  # flushed as it goes
            time.sleep(0.2)
            waited += 0.2
        assert read_trace_lines(trace) >= 20
        runner.send_signal(signal.SIGTERM)
        out, err = runner.communicate(timeout=120)
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.communicate()
    assert runner.returncode == 130, err
    assert "result: interrupted" in out
    kept = read_trace(trace)
    assert kept.end is not None and kept.end.reason == "interrupted"


def test_a_traced_run_keeps_only_what_its_judgement_needs(written: Path) -> None:
    """A run with a trace path keeps the path as numbers and counts its verdicts;
    its judgement agrees with one that keeps every record."""
    streamed = run_sync(EXPERIMENT, duration=20.0, trace=written.parent / "again.jsonl")
    kept = run_sync(EXPERIMENT, duration=20.0)
    assert not streamed.trace.of_kind("sonar") and not streamed.trace.verdicts
    assert streamed.path == kept.path and streamed.failures == kept.failures
    assert streamed.verdict_counts() == kept.verdict_counts()
    assert streamed.control_share() == pytest.approx(kept.control_share())
    assert streamed.took_over(1, 2) == kept.took_over(1, 2)
    assert read_trace(written.parent / "again.jsonl").records == kept.trace.records


def test_another_world_and_an_own_client_from_the_command_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    world = ROOT / "examples" / "worlds" / "two_doors.toml"
    argv = [
        *("--world", str(world), "--duration", "10", "--quiet", "--out", str(tmp_path)),
        *("--client", "commanding_sensors.examples.front_stop:FrontStop:3", "distance=0.6"),
        *("--client", "commanding_sensors.clients:Navigator:10", "speed=0.2", "name='Slow'"),
    ]
    assert experiment1.main(EXPERIMENT, argv) == 0
    out = capsys.readouterr().out
    assert "criteria skipped" in out
    header = read_trace(tmp_path / "experiment1-seed1.jsonl").header
    assert [(c.name, c.priority) for c in header.clients] == [
        ("Collision Avoidance", 1),
        ("Simple Navigation", 9),
        ("Front Stop", 3),
        ("Slow", 10),
    ]
    assert header.world is not None and header.world.name == "two_doors"


def test_the_examples_run_from_any_folder(tmp_path: Path) -> None:
    argv = ["--duration", "5", "--quiet"]
    done = subprocess.run(
        [sys.executable, "-m", "commanding_sensors.examples.experiment3", *argv],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 1, done.stderr  # 5 s: not through a door yet
    assert (tmp_path / "out" / "experiment3-seed1.jsonl").is_file()


def test_replay_overlays_two_runs(
    written: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    other = tmp_path / "other.jsonl"
    run_sync(EXPERIMENT, seed=2, duration=3.0, trace=other)
    both = tmp_path / "both.png"
    assert cli(["replay", str(written), str(other), "--plot", str(both)]) == 0
    assert f"figure: {both}" in capsys.readouterr().out and both.is_file()


def test_the_figure_shows_who_had_control_in_distinct_colours(written: Path) -> None:
    pytest.importorskip("matplotlib")
    from matplotlib.colors import to_rgb

    from commanding_sensors.tooling.figures import CLIENT_COLOURS, control_spans, draw_trace

    trace = read_trace(written)
    spans = control_spans(trace)
    assert {name for name, _, _ in spans} == {"Collision Avoidance", "Simple Navigation"}
    assert all(end >= start for _, start, end in spans)
    figure = draw_trace(trace)
    strip = figure.axes[1]
    assert [t.get_text() for t in strip.get_yticklabels()] == [
        "Collision Avoidance",
        "Simple Navigation",
    ]
    rgb = [to_rgb(c) for c in CLIENT_COLOURS[:4]]  # an experiment has three clients
    closest = min(
        sum((a - b) ** 2 for a, b in zip(x, y, strict=True)) ** 0.5
        for i, x in enumerate(rgb)
        for y in rgb[i + 1 :]
    )
    assert closest > 0.45  # clients 1 and 3 were red and brown, 0.37 apart
