"""Experiments 1 and 2 of the paper on the simulated Create 2: ``examples.experiment1``
and ``examples.experiment2`` as they are, with ``--model create2`` (no sonar: the six
light bumpers and the two bumpers only; the clients built from the description).
20 seeds each, in virtual time (each run takes about a second of wall time)."""

from __future__ import annotations

import pytest

from commanding_sensors.clients import CollisionAvoidance
from commanding_sensors.description import load_description
from commanding_sensors.tooling.runner import run_sync
from examples import experiment1, experiment2

SEEDS = range(1, 21)


def test_the_create2_has_no_sonar_and_reads_its_light_bumpers() -> None:
    avoidance = CollisionAvoidance(description=load_description("create2"))
    groups = avoidance.sensors.config.groups()
    assert all(not g.sonars for g in groups.values())
    assert groups["LS-FRWD"].infrared == (4, 3, 2, 1)
    assert groups["LS-LEFT"].infrared == (0,) and groups["LS-RIGHT"].infrared == (5,)
    assert groups["LS-BKWD"].infrared == ()  # nothing looks backwards on a Create 2


@pytest.mark.parametrize("seed", SEEDS)
def test_experiment1_on_the_simulated_create2(seed: int) -> None:
    result = run_sync(experiment1.EXPERIMENT, seed=seed, model="create2")
    assert result.success, result.failures
    assert result.trace.end is not None and result.trace.end.reason == "finished"
    assert result.trace.header.config["model"] == "create2"


@pytest.mark.parametrize("seed", SEEDS)
def test_experiment2_on_the_simulated_create2(seed: int) -> None:
    result = run_sync(experiment2.EXPERIMENT, seed=seed, model="create2")
    assert result.success, result.failures
