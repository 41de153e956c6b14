"""Experiments 1 and 2 of the paper on the simulated Create 2: the same worlds and
checks as ``examples.experiment1`` and ``examples.experiment2``, the robot the
shipped ``create2`` description (no sonar: the six light bumpers and the two
bumpers only), its clients built from that description.  20 seeds each, in virtual
time (each run takes about a second of wall time)."""

from __future__ import annotations

import dataclasses

import pytest

from commanding_sensors.clients import CollisionAvoidance, GoalSeeker, Navigator, goal_in_odometry
from commanding_sensors.description import load_description
from commanding_sensors.frames import Reactor
from commanding_sensors.sim import World
from commanding_sensors.tooling.runner import run_sync
from examples import experiment1, experiment2

CREATE2 = load_description("create2")
SEEDS = range(1, 21)


def hallway_clients(world: World) -> list[Reactor]:
    """Experiment 1's: collision avoidance (Table 1 over the light bumpers) and the
    navigator.  The hallway's side walls are beyond the light bumpers' reach, so
    the corridor thresholds of the LABMATE's run do not apply."""
    return [CollisionAvoidance(description=CREATE2), Navigator()]


def goal_clients(world: World) -> list[Reactor]:
    assert world.goal is not None
    seeker = GoalSeeker(goal_in_odometry(world.start, (world.goal.x, world.goal.y)))
    return [CollisionAvoidance(description=CREATE2), seeker, Navigator()]


EXPERIMENT1 = dataclasses.replace(experiment1.EXPERIMENT, clients=hallway_clients)
EXPERIMENT2 = dataclasses.replace(experiment2.EXPERIMENT, clients=goal_clients)


def test_the_create2_has_no_sonar_and_reads_its_light_bumpers() -> None:
    avoidance = CollisionAvoidance(description=CREATE2)
    groups = avoidance.sensors.config.groups()
    assert all(not g.sonars for g in groups.values())
    assert groups["LS-FRWD"].infrared == (4, 3, 2, 1)
    assert groups["LS-LEFT"].infrared == (0,) and groups["LS-RIGHT"].infrared == (5,)
    assert groups["LS-BKWD"].infrared == ()  # nothing looks backwards on a Create 2


@pytest.mark.parametrize("seed", SEEDS)
def test_experiment1_on_the_simulated_create2(seed: int) -> None:
    result = run_sync(EXPERIMENT1, seed=seed, description=CREATE2)
    assert result.success, result.failures
    assert result.trace.end is not None and result.trace.end.reason == "finished"


@pytest.mark.parametrize("seed", SEEDS)
def test_experiment2_on_the_simulated_create2(seed: int) -> None:
    result = run_sync(EXPERIMENT2, seed=seed, description=CREATE2)
    assert result.success, result.failures
