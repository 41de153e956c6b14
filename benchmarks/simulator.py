"""The simulator's full step, as a ratio to one plain numpy ray cast, in a small and
a large world.

A full step is what a simulated robot costs per physics tick when every sensor is
read every tick: kinematics and the contact check, the whole 24-sonar ring (5
rays per cone), the 8 infrared sensors and the 8 bumpers.  The *baseline* is one
plain numpy expression casting 120 rays against every segment of the world (no
grid, no culling), measured in the same run, so the ratio means the same on any
machine.  Single thread.  The two worlds are the same floor plan at the same
density, one of about 50 segments and one of about 500: a grid of 5 x 5 m rooms
with a box in each, the robot driving a circle in one room.  As a detail it also
reports the physics step alone (``physics_us_*``: kinematics and contact) and the
exact cast alone (``cast_us_*``: the ring's and the infrared's rays, placed once,
against the segments the ring casts them against, with no placing, culling, noise
or reduction), both of which the ratio includes.  Prints one JSON line.

    python -m benchmarks.simulator
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable

import numpy as np

from commanding_sensors.sim import SimulatedRobot, World
from commanding_sensors.sim.geometry import FloatArray, Rays, cast_banded
from commanding_sensors.sim.sensors import _NEAR_BAND
from commanding_sensors.testing import building

BASELINE_RAYS = 120


def plain_cast(o: FloatArray, d: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """The baseline: nearest crossing of each ray ``o + t d`` with every segment
    ``a -> b``, as one broadcast expression."""
    e = b - a
    denom = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    rx, ry = a[None, :, 0] - o[:, None, 0], a[None, :, 1] - o[:, None, 1]
    t = (rx * e[None, :, 1] - ry * e[None, :, 0]) / denom
    u = (rx * d[:, None, 1] - ry * d[:, None, 0]) / denom
    hit = (np.abs(denom) > 1e-12) & (t >= 0) & (u >= 0) & (u <= 1)
    return np.asarray(np.where(hit, t, np.inf).min(axis=1))


def seconds_per_call(call: Callable[[], object], repeat: int) -> float:
    """The best of three timings of ``repeat`` calls, per call."""
    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(repeat):
            call()
        best = min(best, (time.perf_counter() - start) / repeat)
    return best


def baseline_seconds(world: World, repeat: int) -> float:
    rng = np.random.default_rng(1)
    x, y, _ = world.start
    o = np.array([x, y]) + rng.uniform(-0.25, 0.25, (BASELINE_RAYS, 2))
    angle = rng.uniform(-math.pi, math.pi, BASELINE_RAYS)
    d = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    a, b = world.segments.a, world.segments.b
    with np.errstate(divide="ignore", invalid="ignore"):
        return seconds_per_call(lambda: plain_cast(o, d, a, b), repeat)


def step_seconds(world: World, steps: int) -> float:
    """One full step: the physics, the ring at the step's pose, infrared, bumpers."""
    robot = SimulatedRobot(world, seed=1)
    # Drive a circle of radius 0.5 m: VELOCITY without the event loop.
    robot._v_cmd, robot._w_cmd = 0.4, 0.8
    rng = np.random.default_rng(1)
    sensors = robot.sensors
    poses = np.empty((24, 3))
    for _ in range(200):  # warm the grid cache along the circle
        robot.step()

    def full_step() -> None:
        robot.step()
        pose = robot._true
        poses[:] = pose
        # the ring and the infrared at its end in one cast, as read_sonars and
        # read_infrared take them in a sensing cycle
        _, infrared = sensors.ring_and_infrared(poses, pose, rng)
        sensors.infrared_reading(infrared, rng)
        robot._pressed()

    elapsed = seconds_per_call(full_step, steps)
    assert not robot.telemetry.of_kind("collision"), "the benchmark robot hit a wall"
    return elapsed


def physics_seconds(world: World, steps: int) -> float:
    """The physics step alone (kinematics and contact), on the same circle: a detail
    of the full step, not part of the ratio."""
    robot = SimulatedRobot(world, seed=1)
    robot._v_cmd, robot._w_cmd = 0.4, 0.8
    for _ in range(200):
        robot.step()
    return seconds_per_call(robot.step, steps)


def cast_seconds(world: World, steps: int) -> float:
    """The exact cast alone, at the start pose: a detail of the full step, not part
    of the ratio."""
    robot = SimulatedRobot(world, seed=1)
    sensors = robot.sensors
    x, y, heading = world.start
    poses = np.tile([x, y, heading], (sensors.sonar_count, 1))
    rays = Rays(
        np.concatenate(
            [sensors._sonar_rays.at_poses(poses).rows, sensors._ir_rays.at_pose(x, y, heading).rows]
        ),
        sensors._ring_and_ir_tmax,
    )
    near, far = world.grid.near(x, y, _NEAR_BAND), world.grid.near(x, y, sensors._sonar_reach)
    return seconds_per_call(lambda: cast_banded(rays, near, far, sensors._sonar_settled), steps)


def measure(world: World, steps: int) -> dict[str, float]:
    step = step_seconds(world, steps)
    baseline = baseline_seconds(world, steps)
    physics = physics_seconds(world, steps)
    cast = cast_seconds(world, steps)
    return {
        "step_us": step * 1e6,
        "baseline_us": baseline * 1e6,
        "ratio": step / baseline,
        "physics_us": physics * 1e6,
        "cast_us": cast * 1e6,
    }


def main(steps: int = 3000) -> None:
    small, large = building(3, 2, start_in_middle=True), building(9, 7, start_in_middle=True)
    at_small, at_large = measure(small, steps), measure(large, steps)
    print(
        json.dumps(
            {
                "benchmark": "sim full step (kinematics, contact, 24 sonars x 5 rays, 8 IR, "
                "8 bumpers) / one plain numpy cast of 120 rays against all segments",
                "segments_small": len(small.segments),
                "step_us_small": round(at_small["step_us"], 1),
                "baseline_us_small": round(at_small["baseline_us"], 1),
                "ratio_small": round(at_small["ratio"], 3),
                "physics_us_small": round(at_small["physics_us"], 1),
                "cast_us_small": round(at_small["cast_us"], 1),
                "segments_large": len(large.segments),
                "step_us_large": round(at_large["step_us"], 1),
                "baseline_us_large": round(at_large["baseline_us"], 1),
                "ratio_large": round(at_large["ratio"], 3),
                "physics_us_large": round(at_large["physics_us"], 1),
                "cast_us_large": round(at_large["cast_us"], 1),
            }
        )
    )


if __name__ == "__main__":
    main()
