"""The three levels, logical sensors with alternate programs, the sonar logical
sensors' hysteresis and load-time errors, and the sensing hub (hold, bumpers),
on the real simulator and the real server."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from commanding_sensors import (
    Command,
    CommandName,
    RobotError,
    Server,
    SimulatedRobot,
    SonarScan,
    World,
    clock,
)
from commanding_sensors.clients import CollisionAvoidance, DecisionTable, Navigator
from commanding_sensors.frames import Frame
from commanding_sensors.sensing import SensorHub
from commanding_sensors.sensors import (
    CommandingSensor,
    ConfigError,
    IntelligentSensor,
    LookupTable,
    Measurement,
    ReactionConfig,
    ReactionSensors,
    Rule,
    Rules,
    sonar_sensor,
)
from commanding_sensors.testing import RecordingRobot

WORLDS = Path(__file__).parent.parent / "examples" / "worlds"


def box_world(front: float) -> World:
    """The robot at the origin facing a wall ``front`` m ahead of its centre."""
    return World.from_dict(
        {
            "start": {"x": 0.0, "y": 0.0},
            "rooms": [{"min": [-5.0, -5.0], "max": [front, 5.0]}],
        }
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


# -- the three levels -----------------------------------------------------------


def test_t_and_f_as_function_table_or_rules_interchangeably() -> None:
    async def body() -> list[list[str | None]]:
        robot = SimulatedRobot(box_world(1.0), seed=3)
        frames = [await frame_of(robot)]
        robot.place(0.0, 0.0, math.pi)  # now the wall is 5 m behind the front sonar
        frames.append(await frame_of(robot))
        near = sonar_sensor(0)
        t_variants: list[Callable[[Measurement], str]] = [
            lambda m: "near" if m.value < 1.0 else "clear",
            LookupTable[Measurement, str](
                {True: "near", False: "clear"}, key=lambda m: m.value < 1.0
            ),
            Rules[Measurement, str](
                [Rule("close", lambda m: m.value < 1.0, "near")], default="clear"
            ),
        ]
        f_variants: list[Callable[[str], Command | None]] = [
            lambda e: Command.stop() if e == "near" else None,
            LookupTable[str, Command | None]({"near": Command.stop(), "clear": None}),
            Rules[str, Command | None](
                [Rule("stop", lambda e: e == "near", Command.stop())], default=None
            ),
        ]
        out = []
        for t in t_variants:
            for f in f_variants:
                # CommandingSensor asks for an IntelligentSensor[object, E], which no
                # IntelligentSensor[Measurement, E] is (R is invariant): a package type.
                cs = CommandingSensor("stopper", IntelligentSensor("near-0", near, t), f, 2)
                out.append([None if (c := cs.react(fr)) is None else str(c.name) for fr in frames])
        return out

    results = clock.run(body())
    assert all(r == ["STOP", None] for r in results), results


def test_dumb_sensor_reading_carries_time_and_uncertainty() -> None:
    async def body() -> Any:
        robot = SimulatedRobot(box_world(1.0), seed=3)
        return sonar_sensor(0).read(await frame_of(robot))

    m = clock.run(body())
    assert m.source == "sonar 0" and 0.6 < m.value < 0.9
    assert m.sigma == pytest.approx(0.01 * m.value) and m.time >= 0


# -- logical sensors: hysteresis, tolerance, fallback ----------------------------


def test_hysteresis_holds_the_value_between_the_thresholds() -> None:
    sensor = ReactionSensors().frwd  # close 0.45, far 0.55
    labels = [sensor.classify(v) for v in (1.0, 0.5, 0.44, 0.5, 0.54, 0.56, 0.5)]
    assert labels == ["f", "f", "c", "c", "c", "f", "f"]


def test_output_carries_range_sigma_and_confidence() -> None:
    async def body() -> Any:
        robot = SimulatedRobot(box_world(0.7), seed=3)
        return ReactionSensors().read(await frame_of(robot))

    d = clock.run(body())
    assert d.frwd.label == "c" and d.frwd.range < 0.45
    assert d.frwd.sigma == pytest.approx(0.01 * d.frwd.range)
    assert 0.99 < d.frwd.confidence <= 1.0
    assert d.fallbacks == ()


class FailingSonars:
    """The real simulator, with some sonars made to fail: ``nan`` (out of range),
    ``stuck`` (the same reading every scan) or ``dead`` (the ring stops answering)."""

    def __init__(self, robot: SimulatedRobot, sonars: set[int], mode: str) -> None:
        self.robot = robot
        self.sonars = sonars
        self.mode = mode
        self._stuck: dict[int, float] = {}

    def __getattr__(self, name: str) -> Any:
        return getattr(self.robot, name)

    async def read_sonars(self) -> SonarScan:
        scan = await self.robot.read_sonars()
        if self.mode == "dead":
            raise RobotError("sonar ring: no answer")
        ranges = list(scan.ranges)
        for i in self.sonars:
            if self.mode == "nan":
                ranges[i] = math.nan
            else:
                ranges[i] = self._stuck.setdefault(i, 4.2)
        return scan.model_copy(update={"ranges": tuple(ranges)})


@pytest.mark.parametrize("mode", ["nan", "stuck", "dead"])
def test_fallback_to_infrared_when_the_front_group_fails(mode: str) -> None:
    async def body() -> list[Any]:
        robot = SimulatedRobot(box_world(0.75), seed=5)
        faulty = FailingSonars(robot, {21, 22, 23, 0, 1, 2}, mode)
        sensors = ReactionSensors()
        await robot.execute(Command.go_forward(0.05))
        outs = []
        for seq in range(1, 8):
            distances = sensors.read(await frame_of(faulty, seq))
            outs.append((distances.frwd, sensors.frwd.logical.last, distances.fallbacks))
        return outs

    outs = clock.run(body())
    distance, output, fallbacks = outs[-1]
    assert output is not None and output.fallback and output.program == "infrared"
    note = output.note
    assert "infrared: sees only up to" in note
    assert distance.label == "c" and distance.range < 0.45  # the wall is still seen
    assert any(f.startswith("LS-FRWD: sonar: ") for f in fallbacks)
    expected = {"nan": "out of range", "stuck": "stuck at 4.2", "dead": "did not answer"}[mode]
    assert expected in note
    if mode != "dead":  # the other groups still use their sonars
        assert all(not f.startswith(("LS-LEFT", "LS-RIGHT", "LS-BKWD")) for f in fallbacks)


# -- bad input: clear errors at load time ----------------------------------------


def test_bad_sonar_index_names_the_entry() -> None:
    with pytest.raises(
        ConfigError, match=r"entry LS-FRWD, field sonars\[2\]: .*sonar 24 does not exist"
    ):
        ReactionConfig.load({"LS-FRWD": {"sonars": [0, 1, 24], "close": 0.4, "far": 0.5}})


def test_close_above_far_names_the_entry() -> None:
    with pytest.raises(
        ConfigError, match=r"entry LS-LEFT.*close \(0.9 m\) must be below far \(0.7 m\)"
    ):
        ReactionConfig.load({"LS-LEFT": {"sonars": [3, 4, 5], "close": 0.9, "far": 0.7}})


def test_bad_infrared_index_and_unknown_entry() -> None:
    with pytest.raises(ConfigError, match=r"LS-BKWD, field infrared\[0\].*infrared sensor 9"):
        ReactionConfig.load(
            {"LS-BKWD": {"sonars": [10], "infrared": [9], "close": 0.4, "far": 0.5}}
        )
    with pytest.raises(ConfigError, match="entry LS-UP"):
        ReactionConfig.load({"LS-UP": {"sonars": [10], "close": 0.4, "far": 0.5}})


def test_table_with_a_missing_row_is_refused_when_loaded() -> None:
    rows = [["c", "c", "any", "any", "STOP", "STOP"], ["f", "any", "any", "any", "-", "-"]]
    with pytest.raises(ConfigError, match="no row covers d_left=c, d_right=f, d_frwd=c, d_bkwd=c"):
        DecisionTable.load({"rows": rows}, source="mine.toml")


def test_table_with_contradictory_rows_is_refused_when_loaded() -> None:
    rows = [
        ["any", "any", "any", "any", "-", "-"],
        ["c", "f", "c", "c", "TURN-LEFT", "-"],
    ]
    with pytest.raises(
        ConfigError, match=r"rows\[0\] and rows\[1\] contradict .*moving forward: - vs TURN-LEFT"
    ):
        DecisionTable.load({"rows": rows})


def test_table_with_a_bad_action_names_the_row_and_field() -> None:
    rows = [["any", "any", "any", "any", "GO-UP", "-"]]
    with pytest.raises(ConfigError, match=r"entry rows, field \[0\]\.forward"):
        DecisionTable.load({"rows": rows})


def test_table_from_toml(tmp_path: Path) -> None:
    path = tmp_path / "table.toml"
    path.write_text('either = "TURN-RIGHT"\nrows = [["any", "any", "any", "any", "STOP", "-"]]\n')
    table = DecisionTable.from_toml(path)
    assert table.decide("c", "f", "c", "f", "forward") == "STOP"
    assert table.either == "TURN-RIGHT"


# -- the sensing hub --------------------------------------------------------------


def test_commands_reacting_to_one_reading_are_decided_together() -> None:
    async def body() -> tuple[Any, int, int]:
        robot = SimulatedRobot(World.from_toml(WORLDS / "wall_between.toml"), seed=2)
        async with Server(robot) as server, SensorHub(server) as hub:
            ca, nav = hub.attach(CollisionAvoidance()), hub.attach(Navigator())
            await asyncio.sleep(20)
            return server.history, ca.client.id, nav.client.id

    history, ca_id, nav_id = clock.run(body())
    first = history[0]
    assert first.winner is not None and first.winner.command.name is CommandName.RESET
    assert [s.client_id for s in first.losers] == [nav_id]  # "Rejected RESET from 2"
    took_over = [
        d
        for d in history
        if d.winner and d.winner.client_id == ca_id and any(s.client_id == nav_id for s in d.losers)
    ]
    assert took_over  # Accepted TURN-... from 1 / Rejected GO-FRWD from 2, in one decision


def test_a_late_subscriber_holds_the_decision_until_it_has_reacted() -> None:
    """A subscriber that asks for its first frame only after the frame went out has
    not reacted to it yet: its command still lands in the same decision."""

    async def body() -> list[Any]:
        robot = RecordingRobot()
        async with Server(robot, hold_timeout=1.0) as server, SensorHub(server) as hub:
            fast = server.connect("fast", priority=5)
            slow = server.connect("slow", priority=2)
            fast_readings, slow_readings = hub.subscribe("fast"), hub.subscribe("slow")
            seen = await anext(fast_readings)
            fast.submit_nowait(Command.go_forward(0.2))
            fast_readings.reacted()
            await asyncio.sleep(0)
            assert (await anext(slow_readings)).seq == seen.seq  # asked for it late ...
            for _ in range(10):  # ... and takes ten turns of the loop to react
                await asyncio.sleep(0)
            slow.submit_nowait(Command.turn_left(10))
            slow_readings.reacted()
            await asyncio.sleep(0.01)
            return [d for d in server.history if d.winner is not None]

    decisions = clock.run(body())
    first = decisions[0]
    assert first.winner is not None and first.winner.client == "slow"
    assert [s.client for s in first.losers] == ["fast"]


def test_sensing_goes_on_when_a_frame_callback_raises() -> None:
    async def body() -> int:
        robot = RecordingRobot()
        async with Server(robot) as server, SensorHub(server) as hub:

            def broken(frame: Frame) -> None:
                if frame.seq == 3:
                    raise ValueError("a bug in a recorder")

            hub.on_frame(broken)
            await asyncio.sleep(1.0)
            return hub.frames

    assert clock.run(body()) >= 15  # 20 cycles a second: it did not stop at frame 3


def test_bumper_contact_triggers_the_exit_and_recovery_backs_away() -> None:
    async def body() -> tuple[int, int, Any, bool, Any]:
        robot = SimulatedRobot(box_world(2.0), seed=4)
        async with Server(robot, deadman=None) as server, SensorHub(server) as hub:
            nav = server.connect("pusher", 9)
            await nav.submit(Command.go_forward(0.3))  # nobody avoids: into the wall
            await asyncio.sleep(8)
            exits = server.emergency_exit("bumpers").count
            hub.attach(CollisionAvoidance())
            await asyncio.sleep(6)
            pressed = hub.latest.bumpers.pressed if hub.latest and hub.latest.bumpers else ()
            return exits, hub.contacts, robot.true_pose, any(pressed), server.emergency

    exits, contacts, pose, pressed, emergency = clock.run(body())
    assert exits >= 1 and contacts >= 1
    assert not pressed and not emergency  # backed off the wall, exit released
    assert pose.x < 2.0 - 0.35 - 0.02


def test_a_sensor_that_stops_answering_cannot_stall_sensing(
    caplog: pytest.LogCaptureFixture,
) -> None:
    class Deaf(RecordingRobot):
        async def read_sonars(self) -> SonarScan:
            await asyncio.sleep(3600)  # the sonar board hangs
            raise AssertionError("unreachable")

    async def body() -> list[Frame]:
        frames: list[Frame] = []
        async with Server(Deaf()) as server, SensorHub(server) as hub:
            hub.on_frame(frames.append)
            await asyncio.sleep(10.0)
        return frames

    frames = clock.run(body())
    assert len(frames) >= 3  # one every read_timeout (3 s), not none
    assert all(f.sonar is None and "no answer" in f.errors["sonar"] for f in frames)
    assert all(f.state is not None for f in frames)  # the other readings still come
    assert caplog.text.count("reading the sonar failed") == 1
