"""Steps per second of the simulator's full step, in a small and a large world.

A full step is what a simulated robot costs per physics tick when every sensor is
read every tick: kinematics and the collision check, the whole 24-sonar ring (5
rays per cone) and the 8 infrared sensors.  Single thread.  The two worlds are
the same floor plan at the same density, one of about 50 segments and one of
about 500: a grid of 5 x 5 m rooms with a box in each, the robot driving a
circle in one room.  Prints one JSON line.

    python -m benchmarks.simulator
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np

from commanding_sensors.sim import SimulatedRobot, World

ROOM = 5.0


def building(nx: int, ny: int) -> World:
    """``nx x ny`` rooms (4 walls each) with a 1 x 0.6 m box in each: 8 segments a room."""
    rooms: list[dict[str, Any]] = []
    boxes: list[dict[str, Any]] = []
    for i in range(nx):
        for j in range(ny):
            x, y = i * ROOM, j * ROOM
            rooms.append({"min": [x, y], "max": [x + ROOM, y + ROOM]})
            boxes.append({"center": [x + 3.8, y + 3.6], "size": [1.0, 0.6], "angle_deg": 20.0})
    middle = (nx // 2 * ROOM + 1.6, ny // 2 * ROOM + 2.0)
    data = {
        "name": f"building {nx}x{ny}",
        "start": {"x": middle[0], "y": middle[1], "heading_deg": 0.0},
        "rooms": rooms,
        "boxes": boxes,
    }
    return World.from_dict(data, source="<benchmark>")


def steps_per_second(world: World, steps: int) -> float:
    robot = SimulatedRobot(world, seed=1)
    # Drive a circle of radius 0.5 m: VELOCITY without the event loop.
    robot._v_cmd, robot._w_cmd = 0.4, 0.8
    rng = np.random.default_rng(1)
    sensors = robot.sensors
    poses = np.empty((24, 3))
    for _ in range(200):  # warm the grid cache along the circle
        robot.step()
    start = time.perf_counter()
    for _ in range(steps):
        robot.step()
        pose = robot._true
        poses[:] = pose
        sensors.sonar_ranges(poses, rng)
        sensors.infrared_ranges(*pose, rng)
    elapsed = time.perf_counter() - start
    assert not robot.telemetry.of_kind("collision"), "the benchmark robot hit a wall"
    return steps / elapsed


def main(steps: int = 5000) -> None:
    small, large = building(3, 2), building(9, 7)
    best_small = max(steps_per_second(small, steps) for _ in range(3))
    best_large = max(steps_per_second(large, steps) for _ in range(3))
    print(
        json.dumps(
            {
                "benchmark": "sim full step: kinematics, collision, 24 sonars x 5 rays, 8 IR",
                "segments_small": len(small.segments),
                "steps_per_s_small": round(best_small),
                "segments_large": len(large.segments),
                "steps_per_s_large": round(best_large),
                "cost_ratio_large_over_small": round(best_small / best_large, 2),
            }
        )
    )


if __name__ == "__main__":
    main()
