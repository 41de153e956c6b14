"""Collision avoidance on a Create 2's light bumpers: the two rules for a ring of
short, narrow beams (see :mod:`commanding_sensors.clients.collision_avoidance`).

A wall's end that reached the bumper over the emulator in real time: seen by the
front right light bumper while the robot turned right, then, the turn over, in
the band between the centre right and front right beams that neither sweeps as
the robot drives straight, and the navigator drove the robot into it.  These
frames replay that, by hand, on the real client and the shipped description."""

from __future__ import annotations

import math

import numpy as np

from commanding_sensors.body import to_world
from commanding_sensors.clients import AvoidanceConfig, CollisionAvoidance
from commanding_sensors.clients.collision_avoidance import FrontHalves
from commanding_sensors.commands import Command, CommandName
from commanding_sensors.description import load_description
from commanding_sensors.frames import Frame
from commanding_sensors.robot import BumperState, InfraredScan, Motion, Pose, RobotState

CREATE2 = load_description("create2")
NOTHING = (math.inf,) * 6
FRONT_RIGHT = 4  # the light bumper at -44 degrees


def frame(time: float, pose: Pose, motion: Motion, ranges: tuple[float, ...] = NOTHING) -> Frame:
    state = RobotState(time=time, pose=pose, linear=0.2, angular=0.0, motion=motion)
    infrared = InfraredScan(time=time, ranges=ranges)
    bumpers = BumperState(time=time, pressed=(False, False))
    return Frame(int(time * 20), time, None, infrared, bumpers, state)


def seen_by(sensor: int, distance: float) -> tuple[float, ...]:
    return tuple(distance if i == sensor else math.inf for i in range(6))


def attached(config: AvoidanceConfig | None = None) -> CollisionAvoidance:
    avoid = CollisionAvoidance(description=CREATE2, config=config)
    first = avoid.react(frame(0.0, Pose(0, 0, 0), Motion.STOPPED))
    assert first is not None and first.name is CommandName.RESET
    return avoid


def last_turn_right(avoid: CollisionAvoidance) -> None:
    """Collision avoidance's last turn was to the right (what TURN-L/R keeps when
    the sides tie)."""
    avoid._turn(CommandName.TURN_RIGHT, 20.0)


def turn(command: Command | None) -> CommandName | None:
    return None if command is None else command.name


def test_the_halves_of_the_way_ahead_are_the_front_light_bumpers_left_and_right() -> None:
    front = CollisionAvoidance(description=CREATE2).front
    names = [s.name for s in CREATE2.infrared]
    assert {names[i] for i in front.left} == {"light bumper front left", "light bumper centre left"}
    assert {names[i] for i in front.right} == {
        "light bumper front right",
        "light bumper centre right",
    }
    assert not front.sonar
    assert FrontHalves.of(CollisionAvoidance().sensors, load_description("labmate")).sonar


def test_blind_sides_turn_away_from_what_the_front_sees_not_the_way_turned_last() -> None:
    avoid = attached()
    last_turn_right(avoid)
    command = avoid.react(frame(1.0, Pose(0, 0, 0), Motion.FORWARD, seen_by(FRONT_RIGHT, 0.12)))
    assert turn(command) is CommandName.TURN_LEFT
    avoid = attached()
    command = avoid.react(frame(1.0, Pose(0, 0, 0), Motion.FORWARD, seen_by(1, 0.12)))
    assert turn(command) is CommandName.TURN_RIGHT  # front left: away to the right


def test_a_wall_square_on_keeps_the_last_turn() -> None:
    """Both halves see it about as near: no dithering, the last turn again."""
    avoid = attached()
    last_turn_right(avoid)
    ranges = (math.inf, math.inf, 0.12, 0.125, math.inf, math.inf)
    command = avoid.react(frame(1.0, Pose(0, 0, 0), Motion.FORWARD, ranges))
    assert turn(command) is CommandName.TURN_RIGHT


def _into_the_blind_band() -> tuple[Frame, Frame, Pose]:
    """A point seen by the front right light bumper while turning right, and the
    pose 22 degrees further right, where it lies between the beams, in the path."""
    seen = frame(1.0, Pose(0, 0, 0), Motion.ROTATING, seen_by(FRONT_RIGHT, 0.11))
    sensor = CREATE2.infrared[FRONT_RIGHT]
    point = (
        sensor.x + 0.11 * math.cos(sensor.bearing),
        sensor.y + 0.11 * math.sin(sensor.bearing),
    )
    pose = Pose(0.0, 0.0, math.radians(-22.0))
    x, y = to_world((0.0, 0.0, -pose.heading), np.array(point)).tolist()
    assert 0 < x and 0.088 < -y < 0.115  # in the path, between the beams' sweeps
    turned = frame(1.5, pose, Motion.ROTATING)
    return seen, turned, pose


def test_a_point_seen_while_turning_blocks_the_way_ahead_once_between_the_beams() -> None:
    seen, turned, pose = _into_the_blind_band()
    avoid = attached()
    last_turn_right(avoid)
    assert avoid.react(seen) is None and avoid.react(turned) is None  # rotating
    command = avoid.react(frame(1.6, pose, Motion.FORWARD))  # no beam sees anything
    assert turn(command) is CommandName.TURN_LEFT  # it lies right of the path: away
    assert avoid.distances is not None and avoid.distances.frwd.label == "c"


def test_without_the_memory_the_point_between_the_beams_is_driven_into() -> None:
    seen, turned, pose = _into_the_blind_band()
    avoid = attached(AvoidanceConfig(memory=0.0))
    assert avoid.seen_ahead is None
    avoid.react(seen)
    avoid.react(turned)
    assert avoid.react(frame(1.6, pose, Motion.FORWARD)) is None


def test_what_was_seen_is_forgotten_after_the_memory() -> None:
    seen, turned, pose = _into_the_blind_band()
    avoid = attached(AvoidanceConfig(memory=1.0))
    avoid.react(seen)
    avoid.react(turned)
    assert avoid.react(frame(2.5, pose, Motion.FORWARD)) is None


def test_points_beside_the_path_or_out_of_reach_do_not_block() -> None:
    avoid = attached()
    # the right light bumper (-72 degrees) sees a wall alongside: beside the path
    avoid.react(frame(1.0, Pose(0, 0, 0), Motion.FORWARD, seen_by(5, 0.1)))
    assert avoid.react(frame(1.1, Pose(0.03, 0, 0), Motion.FORWARD)) is None
    assert avoid.seen_ahead is not None
    assert avoid.seen_ahead.ahead(frame(1.1, Pose(0.03, 0, 0), Motion.FORWARD)) == (
        math.inf,
        math.inf,
    )
    # straight ahead but backed away from beyond the infrared's reach
    avoid = attached()
    avoid.react(frame(1.0, Pose(0, 0, 0), Motion.ROTATING, seen_by(2, 0.15)))
    assert avoid.react(frame(1.5, Pose(-0.3, 0, 0), Motion.FORWARD)) is None
