"""The paper's three experiments on each shipped robot (issue 11): the same client
code, the robot's description given with ``model``, the real simulator in virtual
time, sonar noise on.  The LABMATE over the seeds of ``test_experiments``; the
Pioneer 3-DX over seeds 1-20 (about a second of wall time per run)."""

from __future__ import annotations

import itertools

import pytest

from commanding_sensors.tooling.runner import Experiment, run_sync
from examples import experiment1, experiment2, experiment3

EXPERIMENTS: dict[str, Experiment] = {
    "experiment1": experiment1.EXPERIMENT,
    "experiment2": experiment2.EXPERIMENT,
    "experiment3": experiment3.EXPERIMENT,
}
SEEDS = {"labmate": range(1, 5), "p3dx": range(1, 21)}
KNOWN_FAILURES: dict[tuple[str, str, int], str] = {}
"""Runs that fail today, each with why; strict: one that starts passing fails the test,
so the list only shrinks."""


def _cases() -> list[object]:
    cases: list[object] = []
    for model, seeds in SEEDS.items():
        for name in EXPERIMENTS:
            for seed in seeds:
                why = KNOWN_FAILURES.get((model, name, seed))
                marks = [pytest.mark.xfail(reason=why, strict=True)] if why else []
                cases.append(
                    pytest.param(model, name, seed, marks=marks, id=f"{model}-{name}-{seed}")
                )
    return cases


@pytest.mark.parametrize(("model", "name", "seed"), _cases())
def test_the_experiment_succeeds_on_the_robot(model: str, name: str, seed: int) -> None:
    result = run_sync(EXPERIMENTS[name], seed=seed, model=model)
    assert result.trace.header.config["model"] == model
    assert result.failures == []  # the experiment's own check: goal, door, collisions, ...
    assert result.collisions == 0
    scans = result.trace.of_kind("sonar")
    assert scans and len(scans[0].ranges) == {"labmate": 24, "p3dx": 16}[model]


def test_a_wall_met_square_on_is_backed_off_before_the_turn() -> None:
    """Experiment 2, seed 2 on the P3-DX: the front and both sides turn close in
    the same scan (Table 1: GO-BKWD).  Collision avoidance keeps backing until the
    way ahead is clear and then turns, instead of leaving the navigator to drive
    the slowly braking robot back into the wall until its bumpers touch."""
    result = run_sync(EXPERIMENTS["experiment2"], seed=2, model="p3dx")
    assert result.failures == []
    assert not any(any(b.pressed) for b in result.trace.of_kind("bumpers"))
    ours = [
        d.winner.command.name
        for d in result.trace.of_kind("decision")
        if d.winner is not None and d.winner.client == "Collision Avoidance"
    ]
    first = ours.index("GO-BKWD")
    backing = list(itertools.takewhile(lambda name: name == "GO-BKWD", ours[first:]))
    assert len(backing) > 1  # it kept backing off
    assert ours[first + len(backing)] in ("TURN-LEFT", "TURN-RIGHT")
