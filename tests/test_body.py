"""The body defined once (the robot's description), and the one pose transform
checked against the plain one."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from commanding_sensors import clock
from commanding_sensors.body import BUMPER_COUNT, to_world, to_world_pose
from commanding_sensors.description import load_description
from commanding_sensors.robot import INFRARED_COUNT, SONAR_COUNT, Pose, sonar_angles
from commanding_sensors.sim import SimConfig, SimulatedRobot, World

WORLDS = Path(__file__).resolve().parent.parent / "examples" / "worlds"


def plain(origin: Pose, local: Pose) -> Pose:
    """The transform written out, one pose at a time."""
    x0, y0, h0 = origin
    x, y, h = local
    return Pose(
        x0 + math.cos(h0) * x - math.sin(h0) * y,
        y0 + math.sin(h0) * x + math.cos(h0) * y,
        h0 + h,
    )


def test_the_transform_is_the_plain_one_at_random_poses() -> None:
    rng = np.random.default_rng(10)
    for _ in range(50):
        x, y = rng.uniform(-20, 20, 2).tolist()
        origin = Pose(x, y, float(rng.uniform(-7, 7)))
        local = rng.uniform(-5, 5, (7, 3))
        many = to_world(origin, local)
        for row, got in zip(local, many, strict=True):
            want = plain(origin, Pose(*row.tolist()))
            assert got.tolist() == list(want)  # the same arithmetic, to the bit
            assert to_world_pose(origin, Pose(*row.tolist())) == want
        points = to_world(origin, local[:, :2])
        assert points.shape == (7, 2) and np.array_equal(points, many[:, :2])


def test_the_transform_leaves_its_input_alone() -> None:
    local = np.array([[1.0, 0.0, 0.0]])
    moved = to_world(Pose(1.0, 2.0, 0.0), local)
    assert moved.tolist() == [[2.0, 2.0, 0.0]]
    assert local.tolist() == [[1.0, 0.0, 0.0]]


def test_the_simulated_body_is_its_description() -> None:
    for name in ("labmate", "p3dx"):
        description = load_description(name)
        robot = SimulatedRobot(World.from_toml(WORLDS / "hallway.toml"), description=description)
        assert robot.sensors.radius == description.radius
        assert robot.sensors.sonar_count == len(description.sonars)
        assert robot.sensors.bumper_count == len(description.bumpers)
        assert robot.limits == description.robot_limits()
    assert SimulatedRobot(World.from_toml(WORLDS / "hallway.toml")).description.name == "labmate"
    assert SimConfig().drive is None  # the description's


def test_the_labmate_constants_of_its_serial_protocol_are_its_description() -> None:
    labmate = load_description("labmate")
    assert BUMPER_COUNT == len(labmate.bumpers)
    assert SONAR_COUNT == len(labmate.sonars) and INFRARED_COUNT == len(labmate.infrared)
    assert sonar_angles() == labmate.sonar_bearings()


def test_the_simulated_robot_has_its_description_s_bumpers() -> None:
    async def main(name: str) -> int:
        world = World.from_toml(WORLDS / "hallway.toml")
        async with SimulatedRobot(world, description=load_description(name)) as robot:
            return len((await robot.read_bumpers()).pressed)

    assert clock.run(main("labmate")) == BUMPER_COUNT
    assert clock.run(main("p3dx")) == 10
