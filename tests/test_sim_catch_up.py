"""Catching the simulated robot up to now: every public reading advances the
physics first, and a long catch-up jumps (at rest, or in steady motion with no
wall in reach) instead of taking every 10 ms step, with the result the steps give."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from pathlib import Path
from typing import cast

import numpy as np
import pytest

from commanding_sensors import Command, Motion, clock
from commanding_sensors.sim import CollisionRecord, PoseRecord, SimulatedRobot, Telemetry, World
from commanding_sensors.sim.geometry import segment_distance

WORLDS = Path(__file__).resolve().parent.parent / "examples" / "worlds"
HALLWAY = World.from_toml(WORLDS / "hallway.toml")
ROOM = World.from_dict(
    {
        "start": {"x": 0.0, "y": 0.0},
        "rooms": [{"min": [-20, -20], "max": [20, 20]}],
        "boxes": [{"center": [6, 1], "size": [1, 1]}],
    }
)
HOUR = 3600.0


def counting_steps(robot: SimulatedRobot) -> list[int]:
    """Count the physics steps ``robot`` takes one by one (a spy: each still runs)."""
    count = [0]
    step: Callable[[], None] = robot._step

    def counted() -> None:
        count[0] += 1
        step()

    robot._step = counted  # type: ignore[method-assign]
    return count


def test_motion_and_time_read_now_not_the_last_step_taken() -> None:
    async def main() -> None:
        async with SimulatedRobot(HALLWAY) as robot:
            await robot.execute(Command.go_forward(0.5))
            await asyncio.sleep(2.0)
            assert robot.motion is Motion.FORWARD
            await robot.stop()
            await asyncio.sleep(5.0)
            # Nothing read the pose since stop(): the motion must still be now's.
            # mypy keeps the narrowing to FORWARD from above across the awaits.
            assert robot.motion is Motion.STOPPED  # type: ignore[comparison-overlap]
            await asyncio.sleep(1.0)
            assert robot.time == pytest.approx(asyncio.get_running_loop().time())

    clock.run(main())


@pytest.mark.parametrize("limit", [None, 100])
def test_an_hour_at_rest_catches_up_without_stepping_through_it(limit: int | None) -> None:
    async def main() -> None:
        telemetry = Telemetry(limit=limit)
        async with SimulatedRobot(HALLWAY, telemetry=telemetry) as robot:
            steps = counting_steps(robot)
            start = robot.true_pose
            await asyncio.sleep(HOUR)
            await robot.read_sonars()
            assert steps[0] < 200  # an hour is 360,000 steps
            assert robot.true_pose == start
            assert robot.time == pytest.approx(asyncio.get_running_loop().time())
            poses = telemetry.of_kind("pose")
            if limit is None:  # every pose record the steps would have made, 10 Hz
                assert len(poses) == pytest.approx(HOUR * 10, abs=5)
                assert [round(p.time * 10) for p in poses] == list(range(len(poses)))
            else:
                assert len(telemetry.records) == limit
                assert telemetry.dropped >= HOUR * 10 - limit
                ticks = [round(p.time * 10) for p in poses]  # the newest, at 10 Hz
                assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))
                assert ticks[-1] == 36003  # the sonar ring took 0.3 s

    clock.run(main())


def test_an_hour_of_circling_in_the_open_catches_up_in_a_few_steps() -> None:
    async def main() -> None:
        async with SimulatedRobot(ROOM, telemetry=Telemetry(limit=10)) as robot:
            await robot.execute(Command.velocity(0.4, 0.5))
            await asyncio.sleep(10.0)  # the speeds reached: a circle from here on
            x, y, heading = robot.true_pose
            linear, angular = robot.drive.true_velocities(0.4, 0.5)
            radius = linear / angular
            centre = (x - radius * math.sin(heading), y + radius * math.cos(heading))
            steps = counting_steps(robot)
            await asyncio.sleep(HOUR)
            assert (await robot.read_state()).motion is Motion.FORWARD
            assert steps[0] < 1000  # an hour is 360,000 steps
            x, y, _ = robot.true_pose
            assert math.dist((x, y), centre) == pytest.approx(radius, abs=1e-6)

    clock.run(main())


def stepped_and_jumped(
    world: World, command: Command, seconds: float, seed: int
) -> tuple[SimulatedRobot, SimulatedRobot]:
    """Two robots given ``command``: one caught up after ``seconds`` (jumping where
    it can), one stepped through them one step at a time."""

    async def main() -> tuple[SimulatedRobot, SimulatedRobot]:
        jumped, stepped = SimulatedRobot(world, seed=seed), SimulatedRobot(world, seed=seed)
        async with jumped, stepped:
            await jumped.execute(command)
            await stepped.execute(command)
            steps = round(seconds / stepped.config.dt)
            for _ in range(steps):
                stepped.step()
            await asyncio.sleep(steps * stepped.config.dt)
            await jumped.read_state()
            return jumped, stepped

    return clock.run(main())


@pytest.mark.parametrize("seed", range(8))
def test_a_jump_ends_where_the_steps_end(seed: int) -> None:
    rng = np.random.default_rng(seed)
    linear = float(rng.uniform(-1.0, 1.0))
    angular = float(rng.choice([0.0, rng.uniform(-1.5, 1.5)]))
    seconds = float(rng.uniform(5.0, 40.0))
    jumped, stepped = stepped_and_jumped(ROOM, Command.velocity(linear, angular), seconds, seed)
    assert jumped._steps == stepped._steps
    assert jumped.true_pose == pytest.approx(stepped.true_pose, abs=1e-6)
    assert jumped.odometry == pytest.approx(stepped.odometry, abs=1e-6)
    for kind in ("pose", "collision"):
        a, b = jumped.telemetry.of_kind(kind), stepped.telemetry.of_kind(kind)
        assert [r.time for r in a] == pytest.approx([r.time for r in b], abs=1e-9)
        poses_a = np.array([r.true_pose for r in cast(list[PoseRecord | CollisionRecord], a)])
        poses_b = np.array([r.true_pose for r in cast(list[PoseRecord | CollisionRecord], b)])
        assert poses_a.shape == poses_b.shape
        assert np.allclose(poses_a, poses_b, rtol=0, atol=1e-6)


def test_a_jump_stops_short_of_a_wall_and_the_contact_happens_on_time() -> None:
    # Straight at the hallway's end: the contact is stepped, at the step it happens.
    jumped, stepped = stepped_and_jumped(HALLWAY, Command.go_forward(1.0), 60.0, seed=1)
    [hit] = jumped.telemetry.of_kind("collision")
    [expected] = stepped.telemetry.of_kind("collision")
    assert isinstance(hit, CollisionRecord) and isinstance(expected, CollisionRecord)
    assert hit.time == pytest.approx(expected.time, abs=1e-9)
    assert hit.true_pose == pytest.approx(expected.true_pose, abs=1e-6)
    assert jumped.motion is Motion.STOPPED


def test_segment_distance_matches_a_dense_sampling_at_random_segments() -> None:
    rng = np.random.default_rng(7)
    s = np.linspace(0.0, 1.0, 401)
    for _ in range(200):
        p, q = rng.uniform(-2, 2, 2), rng.uniform(-2, 2, 2)
        a, b = rng.uniform(-2, 2, (4, 2)), rng.uniform(-2, 2, (4, 2))
        got = segment_distance(p, q, a, b)
        along = p + s[:, None] * (q - p)
        for i in range(4):
            wall = a[i] + s[:, None] * (b[i] - a[i])
            sampled = np.min(np.linalg.norm(along[:, None] - wall[None], axis=2))
            # the sampling only ever overestimates, by at most a sample's spacing
            assert got[i] <= sampled + 1e-12
            assert sampled - got[i] <= 4 / 400 * 2
