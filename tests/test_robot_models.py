"""The description threaded through: the simulator, the logical sensors, the clients,
the limits at submit and the figures, on the LABMATE (exactly as before) and on the
16-sonar, infrared-less Pioneer 3-DX.  Real simulator, real server, virtual time."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from commanding_sensors import clock
from commanding_sensors.clients import CollisionAvoidance, DoorFinder, SeekerConfig
from commanding_sensors.clients.collision_avoidance import BumperHalves, contact_response
from commanding_sensors.commands import Command, CommandName
from commanding_sensors.description import RobotDescription, load_description
from commanding_sensors.frames import Frame
from commanding_sensors.robot import CommandOutOfLimits, RobotError, SonarScan
from commanding_sensors.sensors import ConfigError, ReactionConfig, ReactionSensors
from commanding_sensors.server import Server
from commanding_sensors.sim import SimulatedRobot, World
from commanding_sensors.tooling import figures
from commanding_sensors.tooling.runner import run_sync
from examples import experiment1

LABMATE = load_description("labmate")
P3DX = load_description("p3dx")
WORLDS = Path(__file__).resolve().parent.parent / "examples" / "worlds"


def box_world(front: float) -> World:
    """The robot at the origin facing a wall ``front`` m ahead of its centre."""
    return World.from_dict(
        {"start": {"x": 0.0, "y": 0.0}, "rooms": [{"min": [-5.0, -5.0], "max": [front, 5.0]}]}
    )


async def frame_of(robot: Any, seq: int = 1) -> Frame:
    errors: dict[str, str] = {}
    try:
        scan = await robot.read_sonars()
    except RobotError as error:
        scan, errors["sonar"] = None, repr(error)
    return Frame(
        seq,
        asyncio.get_running_loop().time(),
        scan,
        await robot.read_infrared(),
        await robot.read_bumpers(),
        await robot.read_state(),
        errors,
    )


# -- the LABMATE: its description gives exactly the defaults ---------------------------


def test_the_labmate_s_description_gives_the_paper_s_configs_exactly() -> None:
    assert ReactionConfig.for_description(LABMATE) == ReactionConfig()
    assert ReactionConfig.for_corridor(2.4, description=LABMATE) == ReactionConfig.for_corridor(2.4)
    assert SeekerConfig.for_description(LABMATE) == SeekerConfig()
    assert BumperHalves.of(LABMATE) == BumperHalves()


# -- the P3-DX: sectors, thresholds, fallback -------------------------------------------


def test_the_p3dx_logical_sensors_group_its_two_rings_by_sector() -> None:
    config = ReactionConfig.for_description(P3DX)
    groups = config.groups()
    assert groups["LS-FRWD"].sonars == (5, 4, 3, 2)
    assert groups["LS-BKWD"].sonars == (13, 12, 11, 10)
    assert set(groups["LS-LEFT"].sonars) == {0, 1, 14, 15}
    assert set(groups["LS-RIGHT"].sonars) == {6, 7, 8, 9}
    # no infrared: each falls back on the sonars next to its quarter
    assert all(g.infrared == () for g in groups.values())
    assert groups["LS-FRWD"].fallback_sonars == (1, 6)
    # the same clearance from the body's front edge as the LABMATE's thresholds mean
    lab_front = ReactionConfig().frwd.close - min(LABMATE.sonar_to_edge(i) for i in (0, 23))
    p3_front = groups["LS-FRWD"].close - min(P3DX.sonar_to_edge(i) for i in (3, 4))
    assert p3_front == pytest.approx(lab_front, abs=1e-6)
    # sides: smaller, so that a wall straight ahead makes the front close first
    assert groups["LS-LEFT"].close < ReactionConfig().left.close
    assert SeekerConfig.for_description(P3DX).period == pytest.approx(8.0)


def test_a_config_naming_a_sensor_the_robot_lacks_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"sonars\[0\]: .*sonar 21 does not exist .*0\.\.15"):
        ReactionSensors(ReactionConfig(), P3DX)  # the LABMATE's groups on a 16-sonar ring
    with pytest.raises(ConfigError, match=r"infrared\[0\].*sensor 7 .*\(the robot has none"):
        ReactionConfig.load(
            {"LS-FRWD": {"sonars": [3], "infrared": [7], "close": 0.4, "far": 0.5}},
            description=P3DX,
        )


def test_the_p3dx_sees_a_wall_ahead_and_on_its_sides() -> None:
    async def body() -> Any:
        robot = SimulatedRobot(box_world(0.6), seed=3, description=P3DX)
        frame = await frame_of(robot)
        assert frame.sonar is not None and len(frame.sonar.ranges) == 16
        assert frame.infrared is not None and frame.infrared.ranges == ()
        return ReactionSensors(description=P3DX).read(frame)

    d = clock.run(body())
    # the wall is 0.6 - 0.166 m ahead of the front sonars at +-10 degrees
    assert d.frwd.label == "c" and d.frwd.range == pytest.approx(0.434, abs=0.02)
    assert d.bkwd.label == "f" and d.fallbacks == ()


class FailingFront:
    """The real simulator, its front sonars reading ``nan``."""

    def __init__(self, robot: SimulatedRobot, sonars: set[int]) -> None:
        self.robot = robot
        self.sonars = sonars

    def __getattr__(self, name: str) -> Any:
        return getattr(self.robot, name)

    async def read_sonars(self) -> SonarScan:
        scan = await self.robot.read_sonars()
        ranges = [math.nan if i in self.sonars else r for i, r in enumerate(scan.ranges)]
        return scan.model_copy(update={"ranges": tuple(ranges)})


def test_without_infrared_a_failed_group_falls_back_on_its_neighbouring_sonars() -> None:
    async def body() -> Any:
        robot = SimulatedRobot(box_world(0.4), seed=5, description=P3DX)
        sensors = ReactionSensors(description=P3DX)
        distances = sensors.read(await frame_of(FailingFront(robot, {2, 3, 4, 5})))
        return distances, sensors.frwd.logical.last

    distances, output = clock.run(body())
    assert output is not None and output.fallback and output.program == "neighbours"
    assert "sonar: 0 of 4 sonars valid" in output.note
    # the +-50 degree sonars still see the wall, by the edge of their cones (35 degrees)
    assert distances.frwd.label == "c"
    assert distances.frwd.range == pytest.approx((0.4 - 0.114) / math.cos(math.radians(35)), 0.03)
    assert any(f.startswith("LS-FRWD: ") for f in distances.fallbacks)


# -- the simulator -----------------------------------------------------------------------


def test_the_simulated_p3dx_fires_its_two_rings_together() -> None:
    async def body() -> SonarScan:
        robot = SimulatedRobot(box_world(3.0), description=P3DX)
        return await robot.read_sonars()

    scan = clock.run(body())
    start = scan.times[0]
    offsets = [t - start for t in scan.times]
    assert offsets[8] == 0.0 and offsets[15] == pytest.approx(offsets[7]) == pytest.approx(0.28)
    assert scan.time - start == pytest.approx(0.32)
    # sonars 3 and 4 look at the wall 3 m ahead from x = 0.166
    assert scan.ranges[3] == pytest.approx(3.0 - 0.166, rel=0.05)


def test_the_p3dx_body_meets_a_wall_with_its_front_edge_and_front_bumpers() -> None:
    robot = SimulatedRobot(box_world(1.0), description=P3DX)
    robot.place(1.0 - 0.21 - 0.01, 0.0, 0.0)  # the front edge 1 cm from the wall
    pressed = robot.sensors.bumpers(*robot.true_pose).tolist()
    assert pressed == [True] * 5 + [False] * 5
    robot.place(1.0 - 0.301 - 0.01, 0.0, math.pi)  # facing away: the rear edge 0.301 m back
    assert robot.sensors.bumpers(*robot.true_pose).tolist() == [False] * 5 + [True] * 5
    with pytest.raises(ValueError, match="overlaps"):
        robot.place(1.0 - 0.25, 0.0, math.pi)
    with pytest.raises(ValueError, match=r"0\.511 x 0\.425 m body overlaps"):
        robot.place(1.0 - 0.2, 0.0, 0.0)


def test_a_robot_with_no_sonars_no_infrared_and_no_bumpers_still_runs() -> None:
    bare = RobotDescription.load(
        {
            "name": "bare",
            "footprint": {"shape": "circle", "diameter": 0.34},
            "drive": {"wheel_base": 0.235},
            "limits": {
                "max_linear": 0.5,
                "max_angular": 4.0,
                "linear_accel": 0.5,
                "angular_accel": 4.0,
                "turn_rate": 1.0,
            },
        }
    )

    async def body() -> tuple[Any, ...]:
        robot = SimulatedRobot(box_world(2.0), description=bare)
        await robot.execute(Command.go_forward(0.3))
        await asyncio.sleep(10.0)  # drives into the wall and stops there
        return (await robot.read_sonars(), await robot.read_bumpers(), robot.true_pose)

    scan, bumpers, pose = clock.run(body())
    assert scan.ranges == () and bumpers.pressed == ()
    assert 2.0 - 0.17 - 0.02 < pose.x < 2.0 - 0.17  # the round body stopped at the wall


def test_a_speed_over_the_p3dx_s_maximum_is_refused_at_submit() -> None:
    async def body() -> str:
        robot = SimulatedRobot(box_world(3.0), description=P3DX)
        async with Server(robot) as server:
            client = server.connect("fast")
            client.submit_nowait(Command.go_forward(1.0))  # its maximum: taken
            with pytest.raises(CommandOutOfLimits) as caught:
                client.submit_nowait(Command.go_forward(1.2))
            return str(caught.value)

    message = clock.run(body())
    assert message == "GO-FRWD speed = 1.2: this robot takes at most 1 m/s"


# -- the clients ---------------------------------------------------------------------------


def test_the_door_finder_reads_the_p3dx_s_side_sonars() -> None:
    finder = DoorFinder(description=P3DX)
    sides = dict(finder.detector._sides)
    assert set(sides[1]) == {0, 1, 14, 15} and set(sides[-1]) == {6, 7, 8, 9}
    assert finder.detector._perpendicular == {1: (0, 15), -1: (7, 8)}
    labmate = DoorFinder().detector
    assert labmate._perpendicular == {1: (5, 6), -1: (17, 18)}


def test_bumper_recovery_knows_the_p3dx_s_front_and_rear_bars() -> None:
    halves = BumperHalves.of(P3DX)
    assert halves.front == frozenset(range(5)) and halves.rear == frozenset(range(5, 10))
    assert halves.right == frozenset({3, 4, 8, 9})
    front_right = [i == 4 for i in range(10)]
    assert contact_response(front_right, halves) == (CommandName.GO_BKWD, CommandName.TURN_LEFT)
    rear_left = [i == 5 for i in range(10)]
    assert contact_response(rear_left, halves) == (CommandName.GO_FRWD, CommandName.TURN_RIGHT)
    assert CollisionAvoidance(description=P3DX).halves == halves


# -- the runner and the figures --------------------------------------------------------


def test_a_run_with_the_p3dx_records_its_model_and_draws_its_echoes() -> None:
    result = run_sync(experiment1.EXPERIMENT, seed=1, duration=15.0, model="p3dx")
    header = result.trace.header
    assert header.config["model"] == "p3dx"
    assert figures.trace_description(result.trace).name == "p3dx"
    scans = result.trace.of_kind("sonar")
    assert scans and all(len(s.ranges) == 16 for s in scans)
    echoes = figures.echo_points(result.trace)
    # the hallway's walls at y = 0 and y = 2.4: the echoes of the four sonars
    # looking square at them (a quarter of all) lie on them
    assert len(echoes) > 100
    near_wall = np.minimum(np.abs(echoes[:, 1]), np.abs(echoes[:, 1] - 2.4))
    assert np.mean(near_wall < 0.02) > 0.2
    assert len(figures.echo_points(result.trace, LABMATE)) == 0  # the wrong ring: none


def test_an_unknown_model_is_refused_by_the_runner(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as refused:  # refused by the parser, at the door
        experiment1.main(experiment1.EXPERIMENT, ["--model", "pr2", "--quiet"])
    assert refused.value.code == 2
    assert "'pr2': not a shipped one" in capsys.readouterr().err


def test_the_emulator_serves_the_model_it_is_given() -> None:
    from commanding_sensors.tooling.emulator import ROBOTS, parse_args

    serving = ROBOTS["sim"](parse_args(["--model", "p3dx", "--experiment", "experiment2"]))
    assert isinstance(serving.robot, SimulatedRobot)
    assert serving.robot.description is P3DX and "simulated p3dx" in serving.about
    default = ROBOTS["sim"](parse_args([]))
    assert isinstance(default.robot, SimulatedRobot)
    assert default.robot.description.name == "labmate"


def test_the_same_seed_gives_the_same_p3dx_run() -> None:
    from commanding_sensors.tooling.trace import to_jsonl
    from examples import experiment3

    def records() -> str:
        result = run_sync(experiment3.EXPERIMENT, seed=4, duration=20.0, model="p3dx")
        return to_jsonl(result.trace.records)

    first, second = records(), records()
    assert first.count("\n") > 100 and first == second
