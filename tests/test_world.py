"""World files: the shipped worlds load, and bad worlds fail naming file, entry, field."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from commanding_sensors.sim import World, WorldError

WORLDS = Path(__file__).resolve().parent.parent / "examples" / "worlds"

HALL = """
name = "t"
[start]
x = 1.0
y = 1.0
[[walls]]
points = [[0, 0], [10, 0], [10, 2], [0, 2]]
closed = true
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


def test_shipped_worlds_load() -> None:
    hallway = World.from_toml(WORLDS / "hallway.toml")
    assert [d.open for d in hallway.doors] == [True]
    between = World.from_toml(WORLDS / "wall_between.toml")
    assert between.goal is not None and between.goal[:2] == (10.0, 4.0)
    two = World.from_toml(WORLDS / "two_doors.toml")
    assert len(two.doors) == 2 and two.doors[0].at[0] != two.doors[1].at[0]
    assert all(d.open for d in two.doors)


def test_field_error_names_file_entry_and_field(tmp_path: Path) -> None:
    path = write(tmp_path, HALL + "[[walls]]\npoints = [[3, 3]]\n")
    with pytest.raises(WorldError) as err:
        World.from_toml(path)
    message = str(err.value)
    assert str(path) in message and "walls[1]" in message and "points" in message


def test_unknown_field_is_refused(tmp_path: Path) -> None:
    with pytest.raises(WorldError, match=r"boxes\[0\].*colour"):
        World.from_toml(write(tmp_path, HALL + "[[boxes]]\ncenter=[5,1]\nsize=[1,1]\ncolour=1\n"))


def test_non_finite_coordinates_are_refused(tmp_path: Path) -> None:
    with pytest.raises(WorldError, match=r"start\.x"):
        World.from_toml(write(tmp_path, HALL.replace("x = 1.0", "x = inf")))
    with pytest.raises(WorldError, match=r"walls\[0\]"):
        World.from_toml(write(tmp_path, HALL.replace("[10, 0]", "[nan, 0]")))


def test_start_inside_a_wall(tmp_path: Path) -> None:
    text = HALL + "[[walls]]\npoints = [[1, 0.5], [1, 1.5]]\n"
    with pytest.raises(WorldError, match=r"start.*overlaps walls\[1\]"):
        World.from_toml(write(tmp_path, text))


def test_start_inside_a_box(tmp_path: Path) -> None:
    text = HALL + "[[boxes]]\ncenter = [1, 1]\nsize = [1.5, 1.5]\n"  # box bigger than the body
    with pytest.raises(WorldError, match=r"boxes\[0\]"):
        World.from_toml(write(tmp_path, text))


def test_door_not_in_any_wall(tmp_path: Path) -> None:
    text = HALL + "[[doors]]\nat = [5, 1]\nwidth = 0.8\n"
    with pytest.raises(WorldError, match=r"doors\[0\].*not set in any wall"):
        World.from_toml(write(tmp_path, text))


def test_door_must_fit_in_its_wall(tmp_path: Path) -> None:
    text = HALL + "[[doors]]\nat = [9.8, 0]\nwidth = 0.8\n"  # sticks out past the corner
    with pytest.raises(WorldError, match="not set in any wall"):
        World.from_toml(write(tmp_path, text))


def test_open_door_is_a_gap_closed_door_is_not(tmp_path: Path) -> None:
    opened = World.from_toml(write(tmp_path, HALL + "[[doors]]\nat = [5, 0]\nwidth = 1.0\n"))
    lengths = sorted(
        round(math.dist(a, b), 6) for a, b in zip(opened.segments.a, opened.segments.b, strict=True)
    )
    assert lengths == [2.0, 2.0, 4.5, 4.5, 10.0]
    closed = World.from_toml(
        write(tmp_path, HALL + "[[doors]]\nat = [5, 0]\nwidth = 1.0\nopen = false\n")
    )
    assert len(closed.segments) == 4 and not closed.doors[0].open


@pytest.mark.parametrize(
    ("old", "new", "entry", "field"),
    [
        ("x = 1.0", "x = true", "start", "start.x"),
        ("y = 1.0", 'y = "1"', "start", "start.y"),
        ("[10, 0]", "[10, false]", "walls[0]", "walls[0].points[1][1]"),
        ("closed = true", "closed = 1", "walls[0]", "walls[0].closed"),
        ('name = "t"', "name = 7", "", "name"),
    ],
)
def test_a_bool_or_a_string_is_not_a_number_nor_a_number_a_bool(
    tmp_path: Path, old: str, new: str, entry: str, field: str
) -> None:
    path = write(tmp_path, HALL.replace(old, new))
    with pytest.raises(WorldError) as err:
        World.from_toml(path)
    message = str(err.value)
    assert message.startswith(f"{path}: ")
    assert (f"entry {entry}, field {field}:" if entry else f": field {field}:") in message


def test_integers_are_numbers(tmp_path: Path) -> None:
    world = World.from_toml(write(tmp_path, HALL.replace("x = 1.0", "x = 1")))
    assert world.start.x == 1.0 and isinstance(world.start.x, float)
