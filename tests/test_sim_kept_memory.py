"""The sonar ring and the infrared, placed together in memory kept from one cast to
the next, read bit for bit what casting them apart in fresh memory reads, at any
pose (hypothesis draws them), in small and large worlds, whatever was cast before."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from commanding_sensors.description import load_description
from commanding_sensors.sim import SimulatedRobot, World
from commanding_sensors.sim.sensors import Sensors
from commanding_sensors.testing import building

WORLDS = Path(__file__).resolve().parent.parent / "examples" / "worlds"


ROBOTS = [
    SimulatedRobot(world, description=load_description(model))
    for world in (World.from_toml(WORLDS / "hallway.toml"), building(3, 2), building(9, 7))
    for model in ("labmate", "p3dx")
]
"""Each robot's sensors keep their memory from one example to the next."""


def fresh(robot: SimulatedRobot) -> Sensors:
    """A robot's sensors anew: nothing cast before."""
    config = robot.config
    return Sensors(
        robot.world.grid,
        robot.description,
        robot.drive,
        config.sonar,
        config.infrared,
        config.bumpers,
    )


@settings(max_examples=400, deadline=None, derandomize=True)
@given(
    which=st.integers(0, len(ROBOTS) - 1),
    place=st.tuples(st.floats(0, 1), st.floats(0, 1), st.floats(-math.pi, math.pi)),
    spread=st.sampled_from([0.0, 0.05, 0.3, 3.0]),
    seed=st.integers(0, 2**31),
)
def test_the_ring_and_infrared_read_alike_in_kept_and_in_fresh_memory(
    which: int, place: tuple[float, float, float], spread: float, seed: int
) -> None:
    robot = ROBOTS[which]
    sensors = robot.sensors
    segments = robot.world.segments
    low = np.minimum(segments.a, segments.b).min(axis=0)
    high = np.maximum(segments.a, segments.b).max(axis=0)
    x, y = (low + (high - low) * np.array(place[:2])).tolist()
    pose = (x, y, place[2])
    rng = np.random.default_rng(seed)
    poses = np.array(pose) + rng.uniform(-spread, spread, (sensors.sonar_count, 3))
    end = (float(poses[-1, 0]), float(poses[-1, 1]), float(poses[-1, 2]))
    ring, infrared = sensors.ring_and_infrared(poses, end, np.random.default_rng(seed))
    other = fresh(robot)
    assert ring.tobytes() == other.sonar_ranges(poses, np.random.default_rng(seed)).tobytes()
    assert infrared.tobytes() == other.infrared_distances(*end).tobytes()
    again, _ = other.ring_and_infrared(poses, end, np.random.default_rng(seed))
    assert again.tobytes() == ring.tobytes()
