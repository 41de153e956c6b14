"""Every row of Table 1, in both motion states, through the real logical sensors
fed by the real simulator: for each case a world is built with a wall close on
each side that should read close, the robot placed in it and set moving."""

from __future__ import annotations

import asyncio
import itertools
from typing import Any

import pytest

from commanding_sensors import Command, Motion, SimulatedRobot, World, clock
from commanding_sensors.clients import AvoidanceConfig, CollisionAvoidance, DecisionTable
from commanding_sensors.frames import Frame

# NOTES.md, Table 1, as printed there: (d_left, d_right, d_frwd, d_bkwd) -> (forward, backward)
TABLE_1 = [
    ("c", "c", "c", "c", "STOP", "STOP"),
    ("c", "c", "c", "f", "GO-BKWD", None),
    ("c", "c", "f", "c", None, "GO-FRWD"),
    ("c", "c", "f", "f", None, None),
    ("c", "f", "any", "any", "TURN-RIGHT", "TURN-LEFT"),
    ("f", "c", "any", "any", "TURN-LEFT", "TURN-RIGHT"),
    ("f", "f", "c", "c", "TURN-L/R", "TURN-L/R"),
    ("f", "f", "c", "f", "TURN-L/R", None),
    ("f", "f", "f", "c", None, "TURN-L/R"),
    ("f", "f", "f", "f", None, None),
]


def expected(key: tuple[str, ...], motion: str) -> str | None:
    for *patterns, forward, backward in TABLE_1:
        if all(p in ("any", k) for p, k in zip(patterns, key, strict=True)):
            return forward if motion == "forward" else backward
    raise AssertionError(key)


CASES = [
    (key, motion)
    for key in itertools.product("cf", "cf", "cf", "cf")
    for motion in ("forward", "backward")
]

# A wall 0.4 m from the sonar ring on each side that is to read close; short
# segments, so that no group sees another group's wall.
WALLS = {
    0: [[-0.4, 0.65], [0.4, 0.65]],  # left
    1: [[-0.4, -0.65], [0.4, -0.65]],  # right
    2: [[0.65, -0.35], [0.65, 0.35]],  # front
    3: [[-0.65, -0.35], [-0.65, 0.35]],  # back
}


def world_for(key: tuple[str, ...]) -> World:
    walls: list[dict[str, Any]] = [
        {"points": WALLS[i]} for i, label in enumerate(key) if label == "c"
    ]
    return World.from_dict(
        {
            "name": "case " + "".join(key),
            "start": {"x": 0.0, "y": 0.0},
            "rooms": [{"min": [-5.0, -5.0], "max": [5.0, 5.0]}],
            "walls": walls,
        }
    )


async def react_once(key: tuple[str, ...], motion: str) -> tuple[Command | None, Frame, Any]:
    robot = SimulatedRobot(world_for(key), seed=7)
    go = Command.go_forward(0.02) if motion == "forward" else Command.go_backward(0.02)
    await robot.execute(go)
    await asyncio.sleep(0.2)
    sonar = await robot.read_sonars()
    frame = Frame(
        1,
        asyncio.get_running_loop().time(),
        sonar,
        await robot.read_infrared(),
        await robot.read_bumpers(),
        await robot.read_state(),
    )
    ca = CollisionAvoidance(config=AvoidanceConfig(reset_first=False))
    return ca.react(frame), frame, ca


@pytest.mark.parametrize(
    ("key", "motion"), CASES, ids=lambda v: "".join(v) if isinstance(v, tuple) else v
)
def test_table1_row_through_the_simulator(key: tuple[str, ...], motion: str) -> None:
    command, frame, ca = clock.run(react_once(key, motion))
    assert frame.motion is Motion(motion)
    d = ca.distances
    assert d is not None
    assert d.labels == key, [round(x.range, 2) for x in (d.left, d.right, d.frwd, d.bkwd)]
    assert not d.fallbacks
    want = expected(key, motion)
    got = None if command is None else str(command.name)
    if want == "TURN-L/R":
        assert got in ("TURN-LEFT", "TURN-RIGHT")
    else:
        assert got == want


def test_paper_table_alone() -> None:
    table = DecisionTable.paper()
    for key, motion in CASES:
        want = expected(key, motion)
        got = table.decide(*key, motion)
        assert got == (table.either if want == "TURN-L/R" else want)
        if want == "TURN-L/R":
            assert table.decide(*key, motion, prefer="TURN-RIGHT") == "TURN-RIGHT"
    assert table.decide("c", "c", "c", "c", "rotating") is None
    with pytest.raises(ValueError, match="must be 'c' or 'f'"):
        table.decide("x", "c", "c", "c", "forward")
