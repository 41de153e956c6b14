"""The robot description: loading, refusing bad fields with messages that name them,
the two shipped robots, and the helpers (sectors, firing, geometry, limits)."""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import pytest

from commanding_sensors.commands import Command
from commanding_sensors.description import (
    Circle,
    DescriptionError,
    RobotDescription,
    Sector,
    SensorKind,
    load_description,
    sectors_of,
    shipped_descriptions,
)
from commanding_sensors.errors import CommandingSensorsError
from commanding_sensors.robot import CommandOutOfLimits, RobotLimits


def _labmate_data() -> dict[str, Any]:
    text = resources.files("commanding_sensors").joinpath("descriptions", "labmate.toml")
    return tomllib.loads(text.read_text(encoding="utf-8"))


def _minimal(**changes: Any) -> dict[str, Any]:
    data: dict[str, Any] = {
        "name": "tiny",
        "footprint": {"shape": "circle", "diameter": 0.3},
        "drive": {"wheel_base": 0.2},
        "limits": {
            "max_linear": 0.5,
            "max_angular": 2.0,
            "linear_accel": 0.5,
            "angular_accel": 2.0,
            "turn_rate": 1.0,
        },
    }
    data.update(changes)
    return data


def test_both_shipped_descriptions_load() -> None:
    assert {"labmate", "p3dx"} <= set(shipped_descriptions())
    for name in ("labmate", "p3dx"):
        description = load_description(name)
        assert description.name == name
        assert load_description(name) is description  # read once, shared


def test_the_labmate_is_the_robot_the_simulator_always_modelled() -> None:
    labmate = load_description("labmate")
    assert labmate.outline() == ((0.35, -0.3), (0.35, 0.3), (-0.35, 0.3), (-0.35, -0.3))
    assert len(labmate.sonars) == 24 and len(labmate.infrared) == 8
    assert len(labmate.bumpers) == 8 and labmate.cliffs == ()
    for i, bearing in enumerate(labmate.sonar_bearings()):
        assert bearing == math.radians(7.5 + 15 * i)
        sonar = labmate.sonars[i]
        assert math.hypot(sonar.x, sonar.y) == pytest.approx(0.25)
    assert [s.bearing_deg for s in labmate.infrared] == [45.0 * i for i in range(8)]
    assert labmate.ring_period == pytest.approx(0.3)
    assert labmate.sonar_fire_offsets()[:3] == (0.0, 0.0125, 0.025)
    assert labmate.robot_limits() == RobotLimits()  # the library's defaults are its own


def test_the_p3dx_has_16_sonars_in_two_rings_two_bumper_bars_and_no_infrared() -> None:
    p3dx = load_description("p3dx")
    assert len(p3dx.sonars) == 16 and p3dx.infrared == ()
    assert [s.bearing_deg for s in p3dx.sonars[:8]] == [90, 50, 30, 10, -10, -30, -50, -90]
    assert (p3dx.sonars[11].x, p3dx.sonars[11].y) == (-0.255, -0.027)
    names = [b.name for b in p3dx.bumpers]
    assert names == [f"front-{k}" for k in range(1, 6)] + [f"rear-{k}" for k in range(1, 6)]
    (fx, _), _, (rx, _), _ = p3dx.outline()
    assert fx == 0.210 and rx == pytest.approx(-0.301)
    offsets = p3dx.sonar_fire_offsets()
    assert offsets[0] == offsets[8] == 0.0 and offsets[7] == offsets[15] == pytest.approx(0.28)
    assert p3dx.ring_period == pytest.approx(0.32)


def test_sectors_group_sonars_by_bearing_on_any_ring() -> None:
    labmate = load_description("labmate")
    assert labmate.sectors() == {
        Sector.FRONT: (21, 22, 23, 0, 1, 2),
        Sector.LEFT: (3, 4, 5, 6, 7, 8),
        Sector.BACK: (9, 10, 11, 12, 13, 14),
        Sector.RIGHT: (15, 16, 17, 18, 19, 20),
    }
    # an infrared sensor on a boundary (45 degrees) belongs to both quarters
    assert labmate.sector(SensorKind.INFRARED, "front") == (7, 0, 1)
    assert labmate.sector("infrared", Sector.LEFT) == (1, 2, 3)
    p3dx = load_description("p3dx")
    groups = p3dx.sectors()
    assert groups[Sector.FRONT] == (5, 4, 3, 2)
    assert groups[Sector.BACK] == (13, 12, 11, 10)
    assert set(groups[Sector.LEFT]) == {0, 1, 14, 15}
    assert set(groups[Sector.RIGHT]) == {6, 7, 8, 9}
    assert p3dx.sectors(SensorKind.INFRARED) == {s: () for s in Sector}
    assert sectors_of(0.0) == (Sector.FRONT,)
    assert sectors_of(-45.0) == (Sector.FRONT, Sector.RIGHT)
    assert sectors_of(180.0) == sectors_of(-180.0) == (Sector.BACK,)


def test_body_geometry() -> None:
    labmate = load_description("labmate")
    assert labmate.radius == pytest.approx(math.hypot(0.35, 0.3))
    assert labmate.edge_point(0.0) == pytest.approx((0.35, 0.0))
    assert labmate.edge_point(math.pi / 2) == pytest.approx((0.0, 0.3))
    assert labmate.sonar_to_edge(0) == pytest.approx(
        (0.35 - 0.25 * math.cos(math.radians(7.5))) / math.cos(math.radians(7.5))
    )
    round_robot = RobotDescription.load(_minimal())
    assert isinstance(round_robot.footprint, Circle)
    for x, y in round_robot.outline():  # the polygon circumscribes the circle
        assert math.hypot(x, y) >= 0.15
    for bearing in (0.0, 0.3, 1.0, 2.5):
        assert 0.15 <= round_robot.edge_distance(0.0, 0.0, bearing) <= 0.15 / math.cos(math.pi / 16)


def test_the_limits_it_gives_the_server_refuse_a_speed_over_the_maximum() -> None:
    limits = load_description("p3dx").robot_limits()
    limits.check(Command.go_forward(1.0))
    with pytest.raises(CommandOutOfLimits, match=r"GO-FRWD speed = 1\.5.*at most 1 m/s"):
        limits.check(Command.go_forward(1.5))


def test_a_round_robot_with_light_bumpers_bumpers_cliffs_and_wheel_drops() -> None:
    """The model holds an iRobot Create 2-like robot: round 0.34 m body, six
    light-bumper infrared sensors, two arc bumpers, four cliff sensors, wheel drops."""
    light = [
        {
            "kind": "infrared",
            "name": f"light {b}",
            "x": 0.15 * math.cos(math.radians(b)),
            "y": 0.15 * math.sin(math.radians(b)),
            "bearing_deg": b,
            "max_range": 0.15,
            "cone_deg": 20.0,
        }
        for b in (65.0, 38.0, 13.0, -13.0, -38.0, -65.0)
    ]
    cliffs = [
        {
            "kind": "cliff",
            "x": 0.14 * math.cos(math.radians(b)),
            "y": 0.14 * math.sin(math.radians(b)),
            "bearing_deg": b,
            "max_range": 0.05,
        }
        for b in (70.0, 15.0, -15.0, -70.0)
    ]
    create = RobotDescription.load(
        _minimal(
            name="create2",
            footprint={"shape": "circle", "diameter": 0.34},
            sensors=light + cliffs,
            bumpers=[
                {"shape": "arc", "name": "left", "radius": 0.17, "from_deg": 0, "to_deg": 90},
                {"shape": "arc", "name": "right", "radius": 0.17, "from_deg": -90, "to_deg": 0},
            ],
            wheel_drops=["left", "right"],
        )
    )
    assert len(create.infrared) == 6 and len(create.cliffs) == 4 and create.sonars == ()
    assert create.sector("infrared", "front") == (4, 3, 2, 1)
    assert create.sensor_name("cliff", 0) == "cliff 0"
    assert create.sensor_name("infrared", 0) == "light 65.0"
    (origin, normal), *_ = create.bumpers[0].probes()
    assert origin == pytest.approx((0.17, 0.0)) and normal == pytest.approx((1.0, 0.0))
    assert create.ring_period == 0.0


def test_segment_bumper_probes_look_outward() -> None:
    labmate = load_description("labmate")
    for bumper in labmate.bumpers:
        for (x, y), (nx, ny) in bumper.probes():
            assert nx * x + ny * y > 0
    (origin, normal), *_ = labmate.bumpers[1].probes()  # left-front: along +y side
    assert normal == (0.0, 1.0) and origin == pytest.approx((0.15 * 0.35, 0.3))


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ({"footprint": {"shape": "square", "side": 1}}, r"field footprint.*square"),
        (
            {"footprint": {"shape": "circle", "diameter": -0.3}},
            r"footprint\.circle\.diameter.*-0\.3",
        ),
        (
            {"footprint": {"shape": "rectangle", "length": 0.5, "width": 0.4, "front": 0.6}},
            r"front = 0\.6 m must be less than length = 0\.5 m",
        ),
        (
            {"footprint": {"shape": "polygon", "points": [[0.1, 0], [-0.1, 0.1], [0, 0.1]]}},
            r"not convex and counter-clockwise",
        ),
        ({"limits": {"max_linear": "fast"}}, r"field limits\.max_linear.*'fast'"),
        ({"drive": {"wheel_base": 0.2, "wheelbase": 0.3}}, r"drive\.wheelbase.*Extra inputs"),
        (
            {"sensors": [{"kind": "radar", "x": 0, "y": 0, "bearing_deg": 0, "max_range": 1}]},
            r"field sensors\[0\]\.kind.*'radar'",
        ),
        (
            {
                "sensors": [
                    {
                        "kind": "sonar",
                        "x": 0,
                        "y": 0,
                        "bearing_deg": 0,
                        "max_range": 1,
                        "min_range": 2,
                    }
                ]
            },
            r"sensors\[0\].*min_range = 2 m must be below max_range = 1 m",
        ),
        (
            {"sensors": [{"kind": "sonar", "x": 2.0, "y": 0, "bearing_deg": 0, "max_range": 1}]},
            r"sensors\[0\] \(sonar at x = 2, y = 0\): not on the body",
        ),
        (
            {"sensors": [{"kind": "sonar", "x": 0, "y": 0, "bearing_deg": 400, "max_range": 1}]},
            r"sensors\[0\]\.bearing_deg.*400",
        ),
        (
            {
                "sensors": [{"kind": "sonar", "x": 0, "y": 0, "bearing_deg": 0, "max_range": 1}],
                "firing": {"interval": 0.01, "groups": [[0], [1]]},
            },
            r"firing\.groups = \[\[0\], \[1\]\]: must list each of the 1 sonars",
        ),
        (
            {
                "bumpers": [
                    {"shape": "arc", "name": "b", "radius": 0.15, "from_deg": 10, "to_deg": 5}
                ]
            },
            r"to_deg must exceed from_deg",
        ),
        (
            {
                "bumpers": [
                    {"shape": "arc", "name": "b", "radius": 0.15, "from_deg": 0, "to_deg": 5}
                ]
                * 2
            },
            r"bumpers: the names \['b', 'b'\] repeat one",
        ),
    ],
)
def test_a_bad_field_is_refused_naming_the_field_and_the_value(
    change: dict[str, Any], expected: str
) -> None:
    with pytest.raises(DescriptionError, match=expected) as caught:
        RobotDescription.load(_minimal(**change), "robot.toml")
    assert str(caught.value).startswith("robot.toml: ")
    assert isinstance(caught.value, CommandingSensorsError) and isinstance(caught.value, ValueError)


def test_a_missing_field_is_named() -> None:
    data = _minimal()
    del data["limits"]["turn_rate"]
    with pytest.raises(DescriptionError, match=r"field limits\.turn_rate: Field required"):
        RobotDescription.load(data)


def test_it_is_frozen() -> None:
    labmate = load_description("labmate")
    with pytest.raises(ValueError, match="frozen"):
        labmate.name = "other"


def test_from_toml_and_load_description_by_path(tmp_path: Path) -> None:
    data = _labmate_data()
    lines = ['name = "copy"', 'footprint = { shape = "circle", diameter = 0.5 }']
    lines += ["[drive]", "wheel_base = 0.3", "[limits]"]
    lines += [f"{k} = {v!r}" for k, v in data["limits"].items()]
    path = tmp_path / "copy.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    copy = RobotDescription.from_toml(path)
    assert copy.name == "copy" and copy.sensors == ()
    assert load_description(path) == copy
    assert load_description(str(path)) == copy
    assert copy.robot_limits() == load_description("labmate").robot_limits()


def test_unknown_names_and_unreadable_files_are_refused(tmp_path: Path) -> None:
    with pytest.raises(DescriptionError, match=r"'pr2': not a shipped one \(.*labmate.*p3dx"):
        load_description("pr2")
    with pytest.raises(DescriptionError, match=r"missing\.toml"):
        load_description(tmp_path / "missing.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("name = \n", encoding="utf-8")
    with pytest.raises(DescriptionError, match=r"broken\.toml"):
        RobotDescription.from_toml(broken)
