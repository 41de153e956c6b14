"""Experiment 1 over a real pseudo-terminal (issue 6): the emulator serves the
simulator behind the serial protocol, the runner drives it with --robot serial:PATH,
and the run makes the same decisions, in the same order, along the same route as on
the in-process simulator.  Both run in real time (virtual time cannot wait for a
wire), for a short stretch of the hallway.

How many decisions fit in the stretch and how far the robot gets depend on how fast
the machine is (a busy one polls less often, and the wire adds latency), so nothing
here compares counts or distances: only what was decided, in which order, and that
each run's robot stays on the other's line."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from commanding_sensors import SimulatedRobot, World, clock
from commanding_sensors.robot import Pose
from commanding_sensors.serial.emulator import serve
from commanding_sensors.tooling.runner import RunResult, run, run_sync
from examples import experiment1

# The emulator puts its robot exactly at the start: so does the in-process run here.
EXPERIMENT = dataclasses.replace(experiment1.EXPERIMENT, start_jitter=(0.0, 0.0))

SECONDS = 10.0
EXPERIMENT_START = tuple(World.from_toml(EXPERIMENT.world).start[:2])
SEED = 1


def accepted(result: RunResult) -> list[tuple[str, str]]:
    return [(v.client, str(v.command)) for v in result.trace.verdicts if v.outcome == "accepted"]


def decisions(result: RunResult) -> list[tuple[str, str]]:
    """The accepted commands, each run of the same one counted once."""
    return [key for key, _ in itertools.groupby(accepted(result))]


def off_route(points: np.ndarray, route: np.ndarray) -> np.ndarray:
    """How far each point lies from the polyline ``route``, its ends extended by
    10 m along its first and last segments (one run may have got further)."""
    moved = np.any(np.diff(route, axis=0) != 0, axis=1)
    route = np.vstack([route[:1], route[1:][moved]])  # no segment of length 0
    head, tail = route[1] - route[0], route[-1] - route[-2]
    route = np.vstack(
        [
            route[0] - 10 * head / np.hypot(*head),
            route,
            route[-1] + 10 * tail / np.hypot(*tail),
        ]
    )
    a, b = route[:-1], route[1:]
    ab = b - a
    length2 = np.maximum(np.sum(ab * ab, axis=1), 1e-12)
    t = np.clip(np.einsum("pnk,nk->pn", points[:, None, :] - a[None], ab) / length2, 0, 1)
    nearest = a[None] + t[..., None] * ab[None]
    distances: np.ndarray = np.min(
        np.hypot(*(points[:, None, :] - nearest).transpose(2, 0, 1)), axis=1
    )
    return distances


def test_experiment1_over_serial_matches_the_in_process_simulator() -> None:
    async def over_serial() -> tuple[RunResult, Pose]:
        robot = SimulatedRobot(World.from_toml(EXPERIMENT.world), seed=SEED, realtime=True)
        async with robot, serve(robot) as served:
            result = await run(
                EXPERIMENT,
                seed=SEED,
                duration=SECONDS,
                robot=f"serial:{served.path}",
                realtime=True,
            )
            return result, robot.true_pose

    serial, serial_pose = clock.run(over_serial(), realtime=True)
    direct = run_sync(EXPERIMENT, seed=SEED, duration=SECONDS, realtime=True)

    assert serial.trace.header.robot.startswith("serial:")
    assert len(accepted(serial)) > 5 and len(accepted(direct)) > 5
    # The same decisions in the same order (each run of the same command once).
    assert decisions(serial) == decisions(direct)
    # Both went some way down the hallway, and the robot over the wire ended on the
    # in-process robot's line, heading the same way.
    start = EXPERIMENT_START
    direct_pose = direct.true_path[-1]
    assert math.dist(serial_pose[:2], start) > 0.5 and math.dist(direct_pose[:2], start) > 0.5
    true_route = np.array([p[:2] for p in direct.true_path])
    assert off_route(np.array([serial_pose[:2]]), true_route).max() < 0.05
    assert abs(serial_pose.heading - direct_pose.heading) < 0.05
    # Over serial the runner sees only the odometry: it follows the same route (every
    # odometry point over the wire within 5 cm of the in-process odometry's line).
    wire = np.array([p[:2] for p in serial.path])
    here = np.array([p[:2] for p in direct.odometry_path])
    assert len(wire) > 5 and off_route(wire, here).max() < 0.05
