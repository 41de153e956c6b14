"""The simulated robot in virtual time: closed-form arcs, odometry drift, command
semantics, contact, determinism, telemetry."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import pytest

from commanding_sensors import Command, Motion, Robot, clock
from commanding_sensors.sim import (
    CollisionRecord,
    DriveConfig,
    SimConfig,
    SimulatedRobot,
    World,
    WorldError,
)
from commanding_sensors.tooling.trace import parse_jsonl, to_jsonl

WORLDS = Path(__file__).resolve().parent.parent / "examples" / "worlds"
HALLWAY = World.from_toml(WORLDS / "hallway.toml")
ROOM = World.from_dict(
    {"start": {"x": 0.0, "y": 0.0}, "rooms": [{"min": [-20, -20], "max": [20, 20]}]}
)
IDEAL = DriveConfig(
    max_linear_accel=1e5, max_angular_accel=1e5, wheel_ratio=1.0, wheelbase_true=0.340
)


def closed_form(v: float, w: float, t: float) -> tuple[float, float, float]:
    """Differential drive from the origin facing +x: a circle of radius v / w."""
    return (v / w * math.sin(w * t), v / w * (1 - math.cos(w * t)), w * t)


def test_velocity_follows_the_closed_form_arc() -> None:
    async def main() -> None:
        async with SimulatedRobot(ROOM, config=SimConfig(drive=IDEAL)) as robot:
            await robot.execute(Command.velocity(0.4, 0.5))
            await asyncio.sleep(4.0)
            x, y, th = closed_form(0.4, 0.5, 4.0)
            assert robot.true_pose == pytest.approx((x, y, th), abs=1e-9)
            assert robot.odometry == pytest.approx((x, y, th), abs=1e-9)
            state = await robot.read_state()
            assert state.motion is Motion.FORWARD and state.linear == pytest.approx(0.4)

    clock.run(main())


def test_odometry_drifts_by_the_labmate_wheelbase_error() -> None:
    async def main() -> None:
        async with SimulatedRobot(ROOM) as robot:
            await robot.execute(Command.turn_left(90))
            assert (await robot.read_state()).motion is Motion.ROTATING
            await asyncio.sleep(5.0)
            assert (await robot.read_state()).motion is Motion.STOPPED
            # The odometry turned 90 degrees; the body turned 340 / 337.2 times that.
            assert robot.odometry.heading == pytest.approx(math.pi / 2, abs=1e-9)
            assert robot.true_pose.heading == pytest.approx(math.pi / 2 * 340 / 337.2, abs=1e-9)

    clock.run(main())


def test_straight_run_curves_with_the_wheel_diameter_error() -> None:
    async def main() -> None:
        async with SimulatedRobot(ROOM) as robot:
            await robot.execute(Command.go_forward(0.5))
            await asyncio.sleep(10.0)
            assert robot.odometry.heading == 0.0 and robot.odometry.y == 0.0
            # Right wheel larger: the body curves left at w = v (k-1)/(k+1) * 2 / b.
            k = 1.00121
            w = 0.5 * 2 * (k - 1) / (k + 1) / 0.3372
            ramp = 0.5 / 0.8  # seconds to reach speed
            assert robot.true_pose.heading == pytest.approx(w * (10.0 - ramp / 2), rel=1e-3)

    clock.run(main())


def test_turn_resumes_the_previous_translation() -> None:
    async def main() -> None:
        async with SimulatedRobot(ROOM) as robot:
            await robot.execute(Command.go_forward(0.3))
            await asyncio.sleep(2.0)
            await robot.execute(Command.turn_right(45))
            assert (await robot.read_state()).motion is Motion.ROTATING
            await asyncio.sleep(3.0)
            state = await robot.read_state()
            assert state.motion is Motion.FORWARD and state.linear == pytest.approx(0.3)
            assert state.pose.heading == pytest.approx(-math.pi / 4, abs=1e-9)

    clock.run(main())


def test_stop_brakes_at_the_maximum_deceleration() -> None:
    async def main() -> None:
        async with SimulatedRobot(ROOM) as robot:
            await robot.execute(Command.go_forward(0.8))
            await asyncio.sleep(3.0)
            before = robot.odometry.x
            await robot.stop()
            assert (await robot.read_state()).motion is Motion.FORWARD  # still braking
            await asyncio.sleep(3.0)
            braking = robot.odometry.x - before
            assert braking == pytest.approx(0.8**2 / (2 * 0.8), abs=0.8 * 0.01 + 1e-9)
            state = await robot.read_state()
            assert state.linear == 0.0 and state.motion is Motion.STOPPED

    clock.run(main())


def test_reset_zeroes_the_odometry_only() -> None:
    async def main() -> None:
        async with SimulatedRobot(ROOM) as robot:
            await robot.execute(Command.go_forward(0.5))
            await asyncio.sleep(2.0)
            await robot.execute(Command.reset())
            assert robot.odometry == (0.0, 0.0, 0.0)
            assert robot.true_pose.x > 0.5
            assert (await robot.read_state()).motion is Motion.FORWARD

    clock.run(main())


def test_contact_stops_the_body_presses_bumpers_and_is_recorded() -> None:
    async def main() -> SimulatedRobot:
        async with SimulatedRobot(HALLWAY) as robot:
            robot.place(20.0, 0.6, 0.0)  # 4 m before the cross wall, off the doorway
            await robot.execute(Command.go_forward(0.5))
            await asyncio.sleep(60.0)  # nobody reads anything meanwhile
            assert robot.true_pose.x < 24.0 - 0.35
            assert robot.true_pose.x > 24.0 - 0.35 - 0.02
            bumpers = await robot.read_bumpers()
            assert bumpers.pressed[0] or bumpers.pressed[7]
            assert (await robot.read_state()).motion is Motion.STOPPED
        return robot

    robot = clock.run(main())
    (collision,) = robot.telemetry.of_kind("collision")
    assert isinstance(collision, CollisionRecord)
    assert collision.walls == ("walls[4]",)
    assert 7.0 < collision.time < 9.0


def test_sonar_ring_takes_time_and_stamps_each_sonar() -> None:
    async def main() -> None:
        async with SimulatedRobot(HALLWAY) as robot:
            loop = asyncio.get_running_loop()
            start = loop.time()
            scan = await robot.read_sonars()
            interval = robot.description.firing.interval
            assert scan.time == pytest.approx(start + 24 * interval)
            assert scan.times == pytest.approx([start + i * interval for i in range(24)])
            assert min(scan.ranges) < 1.3 and len(scan.ranges) == 24

    clock.run(main())


async def scripted(robot: SimulatedRobot) -> None:
    async with robot:
        await robot.execute(Command.go_forward(0.4))
        for _ in range(20):
            await robot.read_sonars()
            await robot.read_infrared()
            if min((await robot.read_sonars()).ranges[:3]) < 1.0:
                await robot.execute(Command.turn_left(30))
        await asyncio.sleep(5)


def test_same_seed_same_run_bit_for_bit() -> None:
    runs = []
    for seed in (7, 7, 8):
        robot = SimulatedRobot(HALLWAY, seed=seed)
        clock.run(scripted(robot))
        runs.append(to_jsonl(robot.telemetry.records))
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_telemetry_round_trips_through_json_lines() -> None:
    robot = SimulatedRobot(HALLWAY, seed=3)
    clock.run(scripted(robot))
    kinds = {r.kind for r in robot.telemetry.records}
    assert {"pose", "command", "sonar", "infrared"} <= kinds
    assert parse_jsonl(to_jsonl(robot.telemetry.records)) == list(robot.telemetry.records)


def test_fast_mode_on_a_plain_loop_says_to_use_the_clock_runner() -> None:
    async def main() -> None:
        await SimulatedRobot(HALLWAY, realtime=False).read_state()

    with pytest.raises(RuntimeError, match=r"clock\.run\(main\(\), realtime=False\)"):
        asyncio.run(main())


def test_real_time_mode_runs_on_a_plain_loop() -> None:
    async def main() -> None:
        config = SimConfig(sonar=SimConfig().sonar.model_copy(update={"fire_interval": 0.0005}))
        async with SimulatedRobot(HALLWAY, realtime=True, config=config) as robot:
            assert isinstance(robot, Robot)
            scan = await robot.read_sonars()
            assert len(scan.ranges) == 24

    clock.run(main(), realtime=True)


def test_place_refuses_a_pose_in_a_wall() -> None:
    robot = SimulatedRobot(HALLWAY)
    with pytest.raises(WorldError, match=r"walls\[4\]"):
        robot.place(24.0, 0.5, 0.0)


def test_a_braking_robot_reports_its_motion_until_it_stands_still() -> None:
    async def main() -> list[tuple[Motion, float]]:
        async with SimulatedRobot(ROOM) as robot:
            await robot.execute(Command.go_forward(0.5))
            await asyncio.sleep(3.0)
            await robot.stop()
            seen = []
            for _ in range(30):
                state = await robot.read_state()
                seen.append((state.motion, state.linear))
                await asyncio.sleep(0.05)
            return seen

    seen = clock.run(main())
    assert seen[0][0] is Motion.FORWARD and seen[0][1] > 0.4  # braking, not stopped
    assert all((m is Motion.STOPPED) == (v == 0.0) for m, v in seen)
    assert seen[-1] == (Motion.STOPPED, 0.0)
