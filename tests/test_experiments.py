"""The paper's three experiments as the examples run them (issue 5), on the real
simulator in virtual time, over several seeds with sonar noise on."""

from __future__ import annotations

import asyncio
import re
from pathlib import Path

import pytest

from commanding_sensors import clock
from commanding_sensors.tooling.runner import RunResult, run, run_sync
from commanding_sensors.tooling.trace import read_trace
from examples import experiment1, experiment2, experiment3
from examples.__main__ import main as list_examples

SEEDS = [1, 2, 3, 4]


@pytest.mark.parametrize("seed", SEEDS)
def test_experiment1_travels_the_hallway_near_its_centre(seed: int) -> None:
    result = run_sync(experiment1.EXPERIMENT, seed=seed)
    assert result.failures == []
    assert result.collisions == 0
    assert max(p.x for p in result.path) >= experiment1.END_X
    mean, largest = experiment1.centre_deviation(result)
    assert mean <= experiment1.CENTRE_MEAN_BOUND and largest <= experiment1.CENTRE_MAX_BOUND
    # The log shows collision avoidance taking over: Accepted TURN-... from 1 in a
    # decision where GO-FRWD from 2 was rejected.
    assert any(
        d.winner is not None
        and d.winner.client_id == 1
        and d.winner.command.name.startswith("TURN")
        and any(s.client_id == 2 and s.command.name == "GO-FRWD" for s in d.losers)
        for d in result.trace.decisions
    )


@pytest.mark.parametrize("seed", [12, 148])
def test_experiment1_passes_the_doorway_where_shifts_once_added_up(seed: int) -> None:
    """Seeds 12 and 148 once touched the doorway's post at x = 24: near the cross
    wall the side sonars see it at a slant, and shifts away from it with a Table 1
    turn between them added up to a 40 degree heading (issue 14)."""
    result = run_sync(experiment1.EXPERIMENT, seed=seed)
    assert result.failures == []


@pytest.mark.parametrize("seed", [96, 139])
def test_experiment2_does_not_turn_back_into_a_converging_wall(seed: int) -> None:
    """Seeds 96 and 139 once hit the room's wall: a shift that ran out of time
    with its side still close turned the robot back into it (issue 14)."""
    result = run_sync(experiment2.EXPERIMENT, seed=seed)
    assert result.failures == []


@pytest.mark.parametrize("seed", SEEDS)
def test_experiment2_reaches_the_goal_behind_the_wall(seed: int) -> None:
    result = run_sync(experiment2.EXPERIMENT, seed=seed)
    assert result.failures == []
    assert result.collisions == 0
    assert experiment2.goal_distance(result) <= 0.3
    assert experiment2.avoidance_turned(result)
    # The goal seeker turned the robot back towards the goal too.
    assert result.took_over(client_id=2)


@pytest.mark.parametrize("seed", SEEDS)
def test_experiment3_finds_a_door_and_passes_through_it(seed: int) -> None:
    result = run_sync(experiment3.EXPERIMENT, seed=seed)
    assert result.failures == []
    assert result.collisions == 0
    assert experiment3.through_a_door(result)
    assert result.took_over(client_id=2)  # the door finder steered


def test_the_runner_prints_roster_verdicts_and_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = experiment1.main(experiment1.EXPERIMENT, ["--out", str(tmp_path), "--seed", "2"])
    out = capsys.readouterr().out
    assert status == 0
    lines = out.splitlines()
    assert lines[:3] == [
        "Server starts as process 0",
        "Collision Avoidance: client 1",
        "Simple Navigation: client 2",
    ]
    verdicts = [
        line for line in lines if re.fullmatch(r"(Accepted|Rejected) [A-Z-]+ from \d", line)
    ]
    assert verdicts[:2] == ["Accepted RESET from 1", "Rejected RESET from 2"]
    assert "Accepted GO-FRWD from 2" in verdicts
    for i, line in enumerate(verdicts[:-1]):
        if line.startswith("Accepted TURN-") and line.endswith("from 1"):
            assert verdicts[i + 1] == "Rejected GO-FRWD from 2"
            break
    else:
        pytest.fail("collision avoidance never took over in the log")
    assert "collisions: 0" in out and "result: success" in out
    assert re.search(r"Collision Avoidance: \d+ accepted, \d+ rejected", out)
    trace_path = tmp_path / "experiment1-seed2.jsonl"
    assert f"trace: {trace_path}" in out
    trace = read_trace(trace_path)
    assert trace.header.seed == 2
    assert trace.complete and trace.end is not None and trace.end.reason == "finished"
    if "figure: not drawn" not in out:
        assert (tmp_path / "experiment1-seed2.png").stat().st_size > 20_000


def test_quiet_prints_the_summary_only(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    experiment3.main(experiment3.EXPERIMENT, ["--out", str(tmp_path), "--quiet"])
    out = capsys.readouterr().out
    assert "Accepted" not in out and "result: success" in out


def test_python_m_examples_lists_every_runner(capsys: pytest.CaptureFixture[str]) -> None:
    list_examples()
    out = capsys.readouterr().out
    for name in ("experiment1", "experiment2", "experiment3", "campaign", "supervisor"):
        assert re.search(rf"^  {name} +\S", out, re.MULTILINE), name


def test_an_interrupted_run_keeps_what_it_collected() -> None:
    partial: list[RunResult] = []

    async def interrupted() -> None:
        task = asyncio.create_task(run(experiment1.EXPERIMENT, seed=1, partial=partial))
        await asyncio.sleep(20.0)  # robot seconds, in virtual time
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    clock.run(interrupted())
    (result,) = partial
    assert result.trace.end is not None and result.trace.end.reason == "interrupted"
    assert 19.0 < result.sim_seconds < 21.0
    assert len(result.trace.verdicts) > 50 and result.trace.of_kind("pose")
