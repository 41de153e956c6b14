"""The paper's clients on the hot path, and the door finder's memory over distance.

Frames are recorded once from the simulator (experiment 3's hallway, seed 1,
collision avoidance and the navigator driving, the door finder only watching);
then, with no server and no event loop, fresh reactors react to every recorded
frame: the cost of one ``react`` in microseconds (the median of ``repeats``
passes) for collision avoidance and for the door finder.  The memory: the
recorded hallway is replayed ``laps`` times end to end, each lap shifted along
the hallway's axis by its length, as one long hallway; the door finder's cells
of open evidence and its doors are counted at the end.  Prints one JSON line.

    python -m benchmarks.behaviours [laps]
"""

from __future__ import annotations

import asyncio
import json
import statistics
import sys
import time
from pathlib import Path

from commanding_sensors import clock
from commanding_sensors.clients import (
    AvoidanceConfig,
    CollisionAvoidance,
    DoorFinder,
    DoorFinderConfig,
    Navigator,
)
from commanding_sensors.frames import Frame
from commanding_sensors.robot import Pose
from commanding_sensors.sensing import SensorHub
from commanding_sensors.sensors import ReactionConfig
from commanding_sensors.server import Server
from commanding_sensors.sim import SimulatedRobot, World

WORLD = Path(__file__).resolve().parent.parent / "examples" / "worlds" / "two_doors.toml"
WIDTH = 2.4  # m, the hallway's width
END_X = 22.0  # m of the hallway recorded (odometry)


async def record() -> list[Frame]:
    robot = SimulatedRobot(World.from_toml(WORLD), seed=1)
    frames: list[Frame] = []
    far = asyncio.Event()

    def keep(frame: Frame) -> None:
        frames.append(frame)
        if frame.state is not None and frame.state.pose.x > END_X:
            far.set()

    async with Server(robot) as server, SensorHub(server) as hub:
        hub.on_frame(keep)
        hub.attach(CollisionAvoidance(sensors=ReactionConfig.for_corridor(WIDTH)))
        hub.attach(Navigator())
        await far.wait()
    return frames


def shifted(frame: Frame, dx: float) -> Frame:
    """The frame as if taken ``dx`` m further along the hallway's (odometry) x."""

    def move(pose: Pose) -> Pose:
        return Pose(pose.x + dx, pose.y, pose.heading)

    sonar = frame.sonar and frame.sonar.model_copy(update={"pose": move(frame.sonar.pose)})
    state = frame.state and frame.state.model_copy(update={"pose": move(frame.state.pose)})
    return Frame(frame.seq, frame.time, sonar, frame.infrared, frame.bumpers, state, frame.errors)


def react_cost(make: type[CollisionAvoidance] | type[DoorFinder], frames: list[Frame]) -> float:
    """Microseconds per react, a fresh reactor per pass."""
    reactor = (
        CollisionAvoidance(
            sensors=ReactionConfig.for_corridor(WIDTH), config=AvoidanceConfig(reset_first=False)
        )
        if make is CollisionAvoidance
        else DoorFinder(DoorFinderConfig(steer=False))
    )
    start = time.perf_counter()
    for frame in frames:
        reactor.react(frame)
    return (time.perf_counter() - start) / len(frames) * 1e6


def main(laps: int = 20, repeats: int = 7) -> None:
    frames = clock.run(record())
    ca = statistics.median(react_cost(CollisionAvoidance, frames) for _ in range(repeats))
    finder_us = statistics.median(react_cost(DoorFinder, frames) for _ in range(repeats))
    length = max(f.state.pose.x for f in frames if f.state is not None)
    finder = DoorFinder(DoorFinderConfig(steer=False))
    for lap in range(laps):
        for frame in frames:
            finder.react(shifted(frame, lap * length))
    cells = sum(len(counts) for counts in finder.detector._open.values())
    print(
        json.dumps(
            {
                "benchmark": "behaviours",
                "frames": len(frames),
                "collision_avoidance_react_us": round(ca, 2),
                "door_finder_react_us": round(finder_us, 2),
                "hallway_m": round(length * laps, 1),
                "door_finder_cells": cells,
                "door_finder_doors": len(finder.doors),
            }
        )
    )


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]))
