"""Experiment 1 over a real pseudo-terminal (issue 6): the emulator serves the
simulator behind the serial protocol, the runner drives it with --robot serial:PATH,
and the run makes the same decisions and the same path as on the in-process
simulator.  Both run in real time (virtual time cannot wait for a wire), for a
short stretch of the hallway."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from commanding_sensors import SimulatedRobot, World, clock
from commanding_sensors.robot import Pose
from commanding_sensors.runner import RunResult, run, run_sync
from commanding_sensors.serial.emulator import serve
from examples import experiment1

# The emulator puts its robot exactly at the start: so does the in-process run here.
EXPERIMENT = dataclasses.replace(experiment1.EXPERIMENT, start_jitter=(0.0, 0.0))

SECONDS = 10.0
SEED = 1


def accepted(result: RunResult) -> list[tuple[str, str]]:
    return [(v.client, str(v.command)) for v in result.trace.verdicts if v.outcome == "accepted"]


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
    over_wire, in_process = accepted(serial), accepted(direct)
    assert len(over_wire) > 20
    # The same decisions; the one at the cut-off may fall either side of it.
    assert abs(len(over_wire) - len(in_process)) <= 1
    common = min(len(over_wire), len(in_process))
    assert over_wire[:common] == in_process[:common]
    # The same path within a few centimetres (the wire adds a little latency).
    direct_pose = direct.true_path[-1]
    assert math.dist(serial_pose[:2], direct_pose[:2]) < 0.1
    assert abs(serial_pose.heading - direct_pose.heading) < 0.05
    # Over serial the runner sees only the odometry: it follows the same route
    # (every odometry point over the wire lies within 5 cm of an in-process one: the
    # readings are about 9 cm apart at 0.3 m/s).
    wire = np.array([p[:2] for p in serial.path])
    here = np.array([p[:2] for p in direct.odometry_path])
    gaps = np.min(np.hypot(*(wire[:, None, :] - here[None, :, :]).transpose(2, 0, 1)), axis=1)
    assert len(wire) > 20 and gaps.max() < 0.05
