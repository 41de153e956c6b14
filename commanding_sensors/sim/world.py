"""The world: walls, boxes, rooms and doors, read from a TOML file.

A world file (see ``examples/worlds/``) has these entries, all coordinates in metres::

    name = "hallway"
    [start]                      # the robot's start pose (heading in degrees)
    x = 1.0
    y = 1.0
    heading_deg = 0.0
    [goal]                       # optional: a goal point (and heading) for clients
    x = 9.0
    y = 1.0
    [[walls]]                    # a polyline; two points make one segment
    points = [[0, 0], [30, 0]]
    closed = false               # true joins the last point to the first
    [[boxes]]                    # a rectangular obstacle
    center = [5, 1]
    size = [0.5, 0.5]
    angle_deg = 0
    [[rooms]]                    # a rectangle of four walls
    min = [0, 0]
    max = [10, 8]
    [[doors]]                    # a door set in a wall; an open door is a gap
    at = [24, 1]
    width = 0.9
    open = true
    [[cliffs]]                   # a drop-off (stairs): only cliff sensors see it
    min = [8, 0]
    max = [9, 2.4]

Every entry is validated by pydantic; a bad file raises :class:`WorldError` whose
message names the file, the entry (``walls[2]``) and the field (``points``).
"""

from __future__ import annotations

import itertools
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    StrictBool,
    StrictStr,
    ValidationError,
    model_validator,
)

from ..body import to_world
from ..description import load_description
from ..errors import CommandingSensorsError, explain
from ..robot import Pose
from .geometry import (
    FloatArray,
    SegmentGrid,
    Segments,
    inside_polygon,
    point_segment_distance,
    polygon_overlaps,
    rectangle,
)

Number = Annotated[float, Strict()]
"""A number in a world file: an integer or a float, never a bool nor a string
(TOML's ``x = true`` and ``x = "1"`` are refused, not read as 1)."""
Point = tuple[Number, Number]
Length = Annotated[float, Strict(), Field(gt=0)]

DOOR_TOLERANCE = 0.01
"""A door's centre must lie within this distance (m) of the wall it is set in."""


class WorldError(CommandingSensorsError, ValueError):
    """A world file (or a pose in a world) is not valid; the message says where."""


_ENTRY = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class PoseEntry(BaseModel):
    model_config = _ENTRY
    x: Number
    y: Number
    heading_deg: Number = 0.0


class GoalEntry(BaseModel):
    model_config = _ENTRY
    x: Number
    y: Number
    heading_deg: Number | None = None


class WallEntry(BaseModel):
    model_config = _ENTRY
    points: Annotated[list[Point], Field(min_length=2)]
    closed: StrictBool = False


class BoxEntry(BaseModel):
    model_config = _ENTRY
    center: Point
    size: tuple[Length, Length]
    angle_deg: Number = 0.0


class RoomEntry(BaseModel):
    model_config = _ENTRY
    min: Point
    max: Point


class DoorEntry(BaseModel):
    model_config = _ENTRY
    at: Point
    width: Length
    open: StrictBool = True


class CliffEntry(BaseModel):
    """A drop-off (stairs, a landing's edge): the floor ends over this rectangle.
    Not a wall: only cliff sensors see it (a robot's sonar and infrared look over it)."""

    model_config = _ENTRY
    min: Point
    max: Point
    label: StrictStr = ""

    @model_validator(mode="after")
    def _check(self) -> CliffEntry:
        if not (self.min[0] < self.max[0] and self.min[1] < self.max[1]):
            raise ValueError(f"min {self.min} must lie below and left of max {self.max}")
        return self


class WorldFile(BaseModel):
    """The schema of a world file."""

    model_config = _ENTRY
    name: StrictStr = "world"
    start: PoseEntry
    goal: GoalEntry | None = None
    walls: list[WallEntry] = []
    boxes: list[BoxEntry] = []
    rooms: list[RoomEntry] = []
    doors: list[DoorEntry] = []
    cliffs: list[CliffEntry] = []


def _explain(source: str, error: ValidationError) -> WorldError:
    return WorldError(explain(source, error, whole_path=True))


class Door:
    """A door as set in a wall: its centre, width, state and the wall it is in."""

    def __init__(self, label: str, at: Point, width: float, is_open: bool, wall: str) -> None:
        self.label = label
        self.at = at
        self.width = width
        self.open = is_open
        self.wall = wall

    def __repr__(self) -> str:
        state = "open" if self.open else "closed"
        return f"Door({self.label}, at={self.at}, width={self.width}, {state}, in {self.wall})"


class World:
    """The static world: wall segments (with a culling grid), the start pose, an
    optional goal and the doors.  Build one with :meth:`from_toml` or
    :meth:`from_dict`."""

    def __init__(self, spec: WorldFile, source: str = "<world>") -> None:
        self.spec = spec
        self.source = source
        self.name = spec.name
        s = spec.start
        self.start = Pose(s.x, s.y, math.radians(s.heading_deg))
        g = spec.goal
        self.goal: Pose | None = None
        if g is not None:
            heading = math.nan if g.heading_deg is None else math.radians(g.heading_deg)
            self.goal = Pose(g.x, g.y, heading)
        pieces = self._pieces(spec)
        self.doors: list[Door] = []
        for i, door in enumerate(spec.doors):
            pieces = self._set_door(f"doors[{i}]", door, pieces)
        self.segments = Segments.from_list(pieces)
        self.grid = SegmentGrid(self.segments)
        self._obstacles = [(f"boxes[{i}]", self._box_corners(b)) for i, b in enumerate(spec.boxes)]
        self.cliffs: FloatArray = np.array(
            [(*c.min, *c.max) for c in spec.cliffs], dtype=float
        ).reshape(-1, 4)
        """The drop-offs, one row ``(xmin, ymin, xmax, ymax)`` each."""

    def over_cliff(self, points: ArrayLike) -> NDArray[np.bool_]:
        """For each ``(x, y)`` row of ``points``, whether the floor has ended there."""
        p = np.reshape(np.asarray(points, dtype=float), (-1, 1, 2))
        c = self.cliffs
        inside = (
            (p[..., 0] >= c[:, 0]) & (p[..., 0] <= c[:, 2])
            & (p[..., 1] >= c[:, 1]) & (p[..., 1] <= c[:, 3])
        )  # fmt: skip
        return np.asarray(inside.any(axis=1))

    # -- construction ---------------------------------------------------------

    @classmethod
    def from_toml(cls, path: str | Path) -> World:
        """Read and validate a world file; check the start pose against the default
        robot's footprint.  Raises :class:`WorldError` naming file, entry and field."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise WorldError(f"{path}: not valid TOML: {exc}") from exc
        except OSError as exc:
            raise WorldError(f"{path}: cannot read: {exc.strerror}") from exc
        return cls.from_dict(data, source=str(path))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<world>") -> World:
        """Build a world from the parsed contents of a world file."""
        try:
            spec = WorldFile.model_validate(data)
        except ValidationError as exc:
            raise _explain(source, exc) from None
        world = cls(spec, source)
        world.check_pose(world.start, _default_outline(), what="start")
        return world

    @staticmethod
    def _box_corners(box: BoxEntry) -> FloatArray:
        return to_world((*box.center, math.radians(box.angle_deg)), rectangle(*box.size))

    def _pieces(self, spec: WorldFile) -> list[tuple[Point, Point, str]]:
        pieces: list[tuple[Point, Point, str]] = []

        def polyline(points: list[Point], closed: bool, label: str) -> None:
            ring = [*points, points[0]] if closed else points
            for p, q in itertools.pairwise(ring):
                if p == q:
                    raise WorldError(f"{self.source}: entry {label}: repeated point {p}")
                pieces.append((p, q, label))

        for i, wall in enumerate(spec.walls):
            polyline(list(wall.points), wall.closed, f"walls[{i}]")
        for i, box in enumerate(spec.boxes):
            corners = [(float(x), float(y)) for x, y in self._box_corners(box)]
            polyline(corners, True, f"boxes[{i}]")
        for i, room in enumerate(spec.rooms):
            (x0, y0), (x1, y1) = room.min, room.max
            if not (x1 > x0 and y1 > y0):
                raise WorldError(
                    f"{self.source}: entry rooms[{i}], field max: must exceed min "
                    f"in x and y (min {room.min}, max {room.max})"
                )
            polyline([(x0, y0), (x1, y0), (x1, y1), (x0, y1)], True, f"rooms[{i}]")
        return pieces

    def _set_door(
        self, label: str, door: DoorEntry, pieces: list[tuple[Point, Point, str]]
    ) -> list[tuple[Point, Point, str]]:
        """Find the wall pieces the door is set in; an open door cuts its gap."""
        at = np.array(door.at)
        half = door.width / 2
        out: list[tuple[Point, Point, str]] = []
        walls: list[str] = []
        nearest = math.inf
        for p, q, wall in pieces:
            a, b = np.array(p), np.array(q)
            length = float(np.hypot(*(b - a)))
            along = float(np.dot(at - a, b - a)) / length
            dist = float(point_segment_distance(at, a[None], b[None])[0])
            nearest = min(nearest, dist)
            if dist > DOOR_TOLERANCE or along - half < -1e-9 or along + half > length + 1e-9:
                out.append((p, q, wall))
                continue
            walls.append(wall)
            if not door.open:
                out.append((p, q, wall))
                continue
            unit = (b - a) / length
            for lo, hi in ((0.0, along - half), (along + half, length)):
                if hi - lo > 1e-9:
                    s, e = a + unit * lo, a + unit * hi
                    out.append(((float(s[0]), float(s[1])), (float(e[0]), float(e[1])), wall))
        if not walls:
            raise WorldError(
                f"{self.source}: entry {label}, field at: door at {door.at} (width "
                f"{door.width}) is not set in any wall (nearest wall is {nearest:.3f} m away; "
                "the whole door must lie on one wall segment)"
            )
        self.doors.append(Door(label, door.at, door.width, door.open, ", ".join(walls)))
        return out

    # -- queries --------------------------------------------------------------

    def footprint(self, pose: Pose, outline: FloatArray) -> FloatArray:
        """The body's ``outline`` (robot frame, convex, counter-clockwise) at ``pose``."""
        return to_world(pose, outline)

    def check_pose(self, pose: Pose, outline: FloatArray, what: str = "pose") -> None:
        """Raise :class:`WorldError` if a body of this ``outline`` (robot frame: a
        description's :meth:`~commanding_sensors.description.RobotDescription.outline`)
        at ``pose`` overlaps a wall or an obstacle (or is not finite)."""
        if not all(math.isfinite(v) for v in pose):
            raise WorldError(f"{self.source}: {what} {tuple(pose)} is not finite")
        corners = self.footprint(pose, outline)
        hits = polygon_overlaps(corners, self.segments)
        labels = sorted({self.segments.labels[i] for i in hits})
        for label, box in self._obstacles:
            if inside_polygon((pose.x, pose.y), box) and label not in labels:
                labels.append(label)
        if labels:
            raise WorldError(
                f"{self.source}: {what} ({pose.x:g}, {pose.y:g}, heading "
                f"{math.degrees(pose.heading):g} deg): the robot's {_size(outline)} m "
                f"body overlaps {', '.join(labels)}"
            )

    def __repr__(self) -> str:
        return f"World({self.name!r}, {len(self.segments)} segments, from {self.source})"


def _default_outline() -> FloatArray:
    """The default robot's (the LABMATE's) outline: what a world's start must fit."""
    return np.array(load_description("labmate").outline(), dtype=np.float64)


def _size(outline: FloatArray) -> str:
    """``"0.7 x 0.6"``: a body's extent along and across its heading."""
    length, width = outline.max(axis=0) - outline.min(axis=0)
    return f"{length:g} x {width:g}"
