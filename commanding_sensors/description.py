"""The robot describes itself: its body, its drive's limits and every sensor on it.

A :class:`RobotDescription` is what the simulator, the sensing models, the clients
and the figures need to know about a robot, in one validated, immutable model
loaded from TOML: the footprint (a rectangle, a circle or a convex polygon), the
wheel base, the limits (speeds, accelerations, turns), every range sensor with its
pose on the body, kind, range, cone, noise and firing schedule, the bumpers as
segments or arcs of the body, and the wheel drops.

Shipped descriptions live in ``commanding_sensors/descriptions/``: ``labmate`` (the
paper's robot, as the simulator has always modelled it) and ``p3dx`` (a Pioneer
3-DX).  :func:`load_description` takes a shipped name or a path to a TOML file.

Frames and units: the robot frame has its origin at the centre of rotation (the
midpoint of the drive wheels), +x forward, +y to the left.  Lengths in metres,
speeds in m/s and rad/s, bearings and cones in degrees counter-clockwise from
straight ahead (as robot manuals give them), times in seconds.

A sensor's index is its place among the sensors of its kind, in the order they are
listed: sonar ``i`` is ``SonarScan.ranges[i]``, infrared ``i`` is
``InfraredScan.ranges[i]``, bumper ``i`` is ``BumperState.pressed[i]``.

Sectors: :class:`Sector` splits the bearings into four quarters (front: -45 to 45
degrees, left: 45 to 135, back: 135 to 225, right: 225 to 315); a bearing on a
boundary belongs to both quarters.  :meth:`RobotDescription.sector` lists a kind's
sensors in a quarter, counter-clockwise from its start, which is how the logical
sensors of reaction control group them on any ring.
"""

from __future__ import annotations

import math
import tomllib
from enum import StrEnum
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .errors import CommandingSensorsError, explain
from .robot import RobotLimits

__all__ = [
    "ArcBumper",
    "Circle",
    "DescriptionError",
    "Drive",
    "Firing",
    "Footprint",
    "Limits",
    "Polygon",
    "Rectangle",
    "RobotDescription",
    "Sector",
    "SegmentBumper",
    "Sensor",
    "SensorKind",
    "load_description",
    "sectors_of",
    "shipped_descriptions",
]

_MODEL = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Point = Annotated[tuple[float, float], Field(strict=False)]
"""``(x, y)`` in metres, robot frame (a TOML array of two numbers)."""

_EPS = 1e-9


class DescriptionError(CommandingSensorsError, ValueError):
    """A robot description is not valid (or not found): the message names the
    source, the field and the value."""


# -- the body -------------------------------------------------------------------------


class Rectangle(BaseModel):
    """A rectangular body ``length`` x ``width`` m, facing +x.  ``front`` is how far
    its front edge is ahead of the centre of rotation (default: half the length,
    a body centred on it); the rear edge is ``length - front`` behind."""

    model_config = _MODEL
    shape: Literal["rectangle"] = "rectangle"
    length: Positive
    width: Positive
    front: Positive | None = None

    @model_validator(mode="after")
    def _check(self) -> Self:
        if self.front is not None and self.front >= self.length:
            raise ValueError(
                f"front = {self.front:g} m must be less than length = {self.length:g} m "
                "(the centre of rotation lies inside the body)"
            )
        return self

    @property
    def front_extent(self) -> float:
        """m from the centre of rotation to the front edge."""
        return self.length / 2 if self.front is None else self.front

    @property
    def rear_extent(self) -> float:
        """m from the centre of rotation to the rear edge."""
        return self.length / 2 if self.front is None else self.length - self.front

    def outline(self) -> tuple[tuple[float, float], ...]:
        """Corners counter-clockwise from the front-right one."""
        f, r, hy = self.front_extent, self.rear_extent, self.width / 2
        return ((f, -hy), (f, hy), (-r, hy), (-r, -hy))


class Circle(BaseModel):
    """A round body of ``diameter`` m centred on the centre of rotation.  Its outline
    for contact is the regular polygon of ``sides`` sides that circumscribes
    it (so contact is never later than the circle's)."""

    model_config = _MODEL
    shape: Literal["circle"] = "circle"
    diameter: Positive
    sides: Annotated[int, Field(ge=8, le=64)] = 16

    def outline(self) -> tuple[tuple[float, float], ...]:
        """Vertices counter-clockwise, the first at bearing ``-180/sides`` degrees."""
        r = self.diameter / 2 / math.cos(math.pi / self.sides)
        step = math.tau / self.sides
        return tuple(
            (r * math.cos((k - 0.5) * step), r * math.sin((k - 0.5) * step))
            for k in range(self.sides)
        )


class Polygon(BaseModel):
    """A convex body given by its vertices, counter-clockwise, around the centre of
    rotation."""

    model_config = _MODEL
    shape: Literal["polygon"] = "polygon"
    points: Annotated[tuple[Point, ...], Field(min_length=3, strict=False)]

    @model_validator(mode="after")
    def _check(self) -> Self:
        pts = self.points
        n = len(pts)
        for i in range(n):
            (ax, ay), (bx, by), (cx, cy) = pts[i], pts[(i + 1) % n], pts[(i + 2) % n]
            if (bx - ax) * (cy - by) - (by - ay) * (cx - bx) <= 0:
                raise ValueError(
                    f"points: {list(pts)} is not convex and counter-clockwise "
                    f"(at point {(i + 1) % n}: {pts[(i + 1) % n]})"
                )
        for i in range(n):
            (ax, ay), (bx, by) = pts[i], pts[(i + 1) % n]
            if (bx - ax) * (0 - ay) - (by - ay) * (0 - ax) <= 0:
                raise ValueError(
                    f"points: {list(pts)} does not enclose the centre of rotation (0, 0)"
                )
        return self

    def outline(self) -> tuple[tuple[float, float], ...]:
        return self.points


Footprint = Annotated[Rectangle | Circle | Polygon, Field(discriminator="shape")]


def _outline_distance(
    outline: tuple[tuple[float, float], ...], x: float, y: float, bearing: float
) -> float:
    """How far a ray from ``(x, y)`` (inside the outline) at ``bearing`` (radians)
    travels before it leaves the convex outline."""
    c, s = math.cos(bearing), math.sin(bearing)
    best = math.inf
    n = len(outline)
    for i in range(n):
        (ax, ay), (bx, by) = outline[i], outline[(i + 1) % n]
        ex, ey = bx - ax, by - ay
        denom = c * ey - s * ex
        if abs(denom) < 1e-12:
            continue
        t = ((ax - x) * ey - (ay - y) * ex) / denom
        u = ((ax - x) * s - (ay - y) * c) / denom
        if t >= -_EPS and -_EPS <= u <= 1 + _EPS:
            best = min(best, max(t, 0.0))
    return best


def _inside(outline: tuple[tuple[float, float], ...], x: float, y: float, slack: float) -> bool:
    """Whether ``(x, y)`` lies within the convex outline grown by ``slack`` m."""
    n = len(outline)
    for i in range(n):
        (ax, ay), (bx, by) = outline[i], outline[(i + 1) % n]
        ex, ey = bx - ax, by - ay
        if (ex * (y - ay) - ey * (x - ax)) / math.hypot(ex, ey) < -slack:
            return False
    return True


# -- the drive ------------------------------------------------------------------------


class Limits(BaseModel):
    """What the drive can do.  ``max_linear`` and ``max_angular`` are the fastest
    it goes (a command asking for more is refused at submit); the accelerations
    are the most its speeds change per second (``linear_decel``, when the linear
    speed falls, and STOP's braking: default ``linear_accel``); ``turn_rate`` is
    the rotation rate of TURN-LEFT/TURN-RIGHT; a turn's angle must lie within
    ``min_turn_deg`` and ``max_turn_deg``."""

    model_config = _MODEL
    max_linear: Positive
    """m/s"""
    max_angular: Positive
    """rad/s"""
    linear_accel: Positive
    """m/s²"""
    linear_decel: Positive | None = None
    """m/s²; default ``linear_accel``"""
    angular_accel: Positive
    """rad/s²"""
    turn_rate: Positive
    """rad/s"""
    min_turn_deg: Positive = 0.01
    max_turn_deg: Positive = 360.0

    @model_validator(mode="after")
    def _check(self) -> Self:
        if self.turn_rate > self.max_angular:
            raise ValueError(
                f"turn_rate = {self.turn_rate:g} rad/s exceeds max_angular = "
                f"{self.max_angular:g} rad/s"
            )
        if self.min_turn_deg > self.max_turn_deg:
            raise ValueError(
                f"min_turn_deg = {self.min_turn_deg:g} exceeds max_turn_deg = {self.max_turn_deg:g}"
            )
        return self


class Drive(BaseModel):
    """The differential drive: the nominal ``wheel_base`` (what the controller and
    the odometry believe) and, for the simulator, the systematic odometry errors:
    the effective wheel base (default: the nominal one) and the right/left wheel
    diameter ratio (1: equal wheels)."""

    model_config = _MODEL
    wheel_base: Positive
    """m"""
    wheel_base_true: Positive | None = None
    """m; default ``wheel_base``"""
    wheel_ratio: Positive = 1.0


# -- the sensors -----------------------------------------------------------------------


class SensorKind(StrEnum):
    """What a range sensor is: ``sonar`` (the ring the logical sensors read first),
    ``infrared`` (short-range proximity: the LABMATE's, or the Create 2's light
    bumpers), ``cliff`` (looks down for a floor)."""

    SONAR = "sonar"
    INFRARED = "infrared"
    CLIFF = "cliff"


class Sensor(BaseModel):
    """One sensor on the body: where it sits (``x``, ``y`` in m, robot frame), where
    it looks (``bearing_deg``), what it sees (``min_range`` to ``max_range`` m, a
    cone ``cone_deg`` wide in all) and how well (``noise``: the standard deviation,
    relative to the reading for a sonar, in metres otherwise).  A sonar reading
    under ``min_range`` reads ``min_range``; one over ``max_range`` reads no echo."""

    model_config = _MODEL
    kind: SensorKind = Field(strict=False)
    name: str = ""
    """default: ``"<kind> <index>"``"""
    x: float
    y: float
    bearing_deg: Annotated[float, Field(gt=-360, lt=360)]
    min_range: NonNegative = 0.0
    max_range: Positive
    cone_deg: Annotated[float, Field(ge=0, lt=180)] = 0.0
    noise: NonNegative = 0.0

    @model_validator(mode="after")
    def _check(self) -> Self:
        if self.min_range >= self.max_range:
            raise ValueError(
                f"min_range = {self.min_range:g} m must be below max_range = {self.max_range:g} m"
            )
        return self

    @property
    def bearing(self) -> float:
        """radians, counter-clockwise from straight ahead"""
        return math.radians(self.bearing_deg)

    @property
    def half_cone(self) -> float:
        """degrees either side of the bearing"""
        return self.cone_deg / 2


class Firing(BaseModel):
    """When the sonars fire within one ring: ``groups`` fire one after the other,
    ``interval`` s apart, the sonars of a group together; the ring takes
    ``len(groups) * interval``.  No groups: each sonar alone, in index order."""

    model_config = _MODEL
    interval: NonNegative = 0.0125
    groups: Annotated[
        tuple[
            Annotated[tuple[Annotated[int, Field(ge=0)], ...], Field(min_length=1, strict=False)],
            ...,
        ],
        Field(strict=False),
    ] = ()


class SegmentBumper(BaseModel):
    """A bumper along the straight piece of the body's edge from ``a`` to ``b``; it
    is pressed while a wall is within the simulator's margin of one of its probes,
    at ``fractions`` of the way from ``a`` to ``b``, looking outward (away from
    the centre of rotation)."""

    model_config = _MODEL
    shape: Literal["segment"] = "segment"
    name: Annotated[str, Field(min_length=1)]
    a: Point
    b: Point
    fractions: Annotated[
        tuple[Annotated[float, Field(ge=0, le=1)], ...], Field(min_length=1, strict=False)
    ] = (0.0, 0.25, 0.5, 0.75, 1.0)

    @model_validator(mode="after")
    def _check(self) -> Self:
        (ax, ay), (bx, by) = self.a, self.b
        if math.hypot(bx - ax, by - ay) < _EPS:
            raise ValueError(f"a = {self.a} and b = {self.b}: a bumper needs two distinct ends")
        if abs((bx - ax) * ay - (by - ay) * ax) < _EPS:
            raise ValueError(f"a = {self.a}, b = {self.b}: the line passes through the centre")
        return self

    def probes(self) -> tuple[tuple[tuple[float, float], tuple[float, float]], ...]:
        """``(origin, outward unit normal)`` of each probe."""
        (ax, ay), (bx, by) = self.a, self.b
        ex, ey = bx - ax, by - ay
        length = math.hypot(ex, ey)
        nx, ny = ey / length, -ex / length
        if nx * ax + ny * ay < 0:  # point it away from the centre of rotation
            nx, ny = -nx, -ny
        return tuple(((ax + f * ex, ay + f * ey), (nx, ny)) for f in self.fractions)


class ArcBumper(BaseModel):
    """A bumper along an arc of a round body: ``radius`` m from the centre of
    rotation, from ``from_deg`` counter-clockwise to ``to_deg``; its probes, at
    ``fractions`` of the arc, look radially outward."""

    model_config = _MODEL
    shape: Literal["arc"] = "arc"
    name: Annotated[str, Field(min_length=1)]
    radius: Positive
    from_deg: Annotated[float, Field(gt=-360, lt=360)]
    to_deg: Annotated[float, Field(gt=-360, le=720)]
    fractions: Annotated[
        tuple[Annotated[float, Field(ge=0, le=1)], ...], Field(min_length=1, strict=False)
    ] = (0.0, 0.25, 0.5, 0.75, 1.0)

    @model_validator(mode="after")
    def _check(self) -> Self:
        if not 0 < self.to_deg - self.from_deg <= 360:
            raise ValueError(
                f"from_deg = {self.from_deg:g}, to_deg = {self.to_deg:g}: the arc runs "
                "counter-clockwise, so to_deg must exceed from_deg by at most 360"
            )
        return self

    def probes(self) -> tuple[tuple[tuple[float, float], tuple[float, float]], ...]:
        out = []
        for f in self.fractions:
            angle = math.radians(self.from_deg + f * (self.to_deg - self.from_deg))
            c, s = math.cos(angle), math.sin(angle)
            out.append(((self.radius * c, self.radius * s), (c, s)))
        return tuple(out)


Bumper = Annotated[SegmentBumper | ArcBumper, Field(discriminator="shape")]


class Sector(StrEnum):
    """A quarter of the bearings around the robot (see the module's docstring)."""

    FRONT = "front"
    LEFT = "left"
    BACK = "back"
    RIGHT = "right"

    @property
    def start_deg(self) -> float:
        """Where the quarter starts, counter-clockwise (degrees in ``[0, 360)``)."""
        return _SECTOR_START[self]


_SECTOR_START = {Sector.FRONT: 315.0, Sector.LEFT: 45.0, Sector.BACK: 135.0, Sector.RIGHT: 225.0}


def _offset_in(sector: Sector, bearing_deg: float) -> float:
    """Degrees from the sector's start to ``bearing_deg``, counter-clockwise."""
    offset = (bearing_deg - sector.start_deg) % 360.0
    return 0.0 if offset > 360.0 - _EPS else offset


def sectors_of(bearing_deg: float) -> tuple[Sector, ...]:
    """The quarters ``bearing_deg`` lies in: one, or two on a boundary."""
    return tuple(s for s in Sector if _offset_in(s, bearing_deg) <= 90.0 + _EPS)


# -- the description -------------------------------------------------------------------


class RobotDescription(BaseModel):
    """One robot: ``name``, ``footprint``, ``drive``, ``limits``, ``sensors``,
    ``firing`` (the sonar ring's schedule), ``bumpers`` and ``wheel_drops`` (their
    names).  Immutable; build it with :meth:`from_toml`, :meth:`load` or
    :func:`load_description`."""

    model_config = _MODEL
    name: Annotated[str, Field(min_length=1)]
    footprint: Footprint
    drive: Drive
    limits: Limits
    sensors: Annotated[tuple[Sensor, ...], Field(strict=False)] = ()
    firing: Firing = Firing()
    bumpers: Annotated[tuple[Bumper, ...], Field(strict=False)] = ()
    wheel_drops: Annotated[
        tuple[Annotated[str, Field(min_length=1)], ...], Field(strict=False)
    ] = ()

    @model_validator(mode="after")
    def _check(self) -> Self:
        outline = self.footprint.outline()
        for i, sensor in enumerate(self.sensors):
            if not _inside(outline, sensor.x, sensor.y, 0.02):
                raise ValueError(
                    f"sensors[{i}] ({sensor.kind} at x = {sensor.x:g}, y = {sensor.y:g}): "
                    "not on the body"
                )
        count = len(self.sonars)
        groups = self.firing.groups
        if groups:
            listed = sorted(i for g in groups for i in g)
            if listed != list(range(count)):
                raise ValueError(
                    f"firing.groups = {[list(g) for g in groups]}: must list each of the "
                    f"{count} sonars (0..{count - 1}) exactly once"
                )
        names = [b.name for b in self.bumpers]
        if len(set(names)) != len(names):
            raise ValueError(f"bumpers: the names {names} repeat one")
        return self

    # -- loading ---------------------------------------------------------------------

    @classmethod
    def load(cls, data: dict[str, Any], source: str = "<robot description>") -> RobotDescription:
        """Validate ``data``; a bad entry raises :class:`DescriptionError` naming the
        source, the field and the value."""
        try:
            return cls.model_validate(data)
        except ValidationError as error:
            raise DescriptionError(explain(source, error, whole_path=True)) from None

    @classmethod
    def from_toml(cls, path: str | Path) -> RobotDescription:
        """Read and validate a TOML file (an unreadable or invalid file raises
        :class:`DescriptionError` naming it)."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
            raise DescriptionError(f"{path}: {error}") from error
        return cls.load(data, str(path))

    # -- the sensors by kind -----------------------------------------------------------

    def of_kind(self, kind: SensorKind | str) -> tuple[Sensor, ...]:
        """The sensors of ``kind``, in index order."""
        return tuple(s for s in self.sensors if s.kind == kind)

    @property
    def sonars(self) -> tuple[Sensor, ...]:
        return self.of_kind(SensorKind.SONAR)

    @property
    def infrared(self) -> tuple[Sensor, ...]:
        return self.of_kind(SensorKind.INFRARED)

    @property
    def cliffs(self) -> tuple[Sensor, ...]:
        return self.of_kind(SensorKind.CLIFF)

    def sensor_name(self, kind: SensorKind | str, index: int) -> str:
        """Sensor ``index`` of ``kind``'s name (``"sonar 3"`` when it has none)."""
        sensor = self.of_kind(kind)[index]
        return sensor.name or f"{SensorKind(kind).value} {index}"

    def sonar_bearings(self) -> tuple[float, ...]:
        """Each sonar's bearing in radians, in index order."""
        return tuple(s.bearing for s in self.sonars)

    def sonar_fire_offsets(self) -> tuple[float, ...]:
        """When each sonar fires, in seconds after the ring starts (index order)."""
        count = len(self.sonars)
        interval = self.firing.interval
        if not self.firing.groups:
            return tuple(i * interval for i in range(count))
        offsets = [0.0] * count
        for slot, group in enumerate(self.firing.groups):
            for i in group:
                offsets[i] = slot * interval
        return tuple(offsets)

    @property
    def ring_period(self) -> float:
        """Seconds one firing of the whole sonar ring takes."""
        slots = len(self.firing.groups) if self.firing.groups else len(self.sonars)
        return slots * self.firing.interval

    def sector(self, kind: SensorKind | str, sector: Sector | str) -> tuple[int, ...]:
        """Indices of ``kind``'s sensors whose bearing lies in ``sector``,
        counter-clockwise from the sector's start."""
        sector = Sector(sector)
        inside = [
            (_offset_in(sector, s.bearing_deg), i)
            for i, s in enumerate(self.of_kind(kind))
            if _offset_in(sector, s.bearing_deg) <= 90.0 + _EPS
        ]
        return tuple(i for _, i in sorted(inside))

    def sectors(self, kind: SensorKind | str = SensorKind.SONAR) -> dict[Sector, tuple[int, ...]]:
        """:meth:`sector` for each of the four quarters."""
        return {s: self.sector(kind, s) for s in Sector}

    # -- geometry ------------------------------------------------------------------------

    def outline(self) -> tuple[tuple[float, float], ...]:
        """The body's outline for contact: a convex polygon, counter-clockwise."""
        return self.footprint.outline()

    @property
    def radius(self) -> float:
        """m: the farthest any point of the body is from the centre of rotation."""
        return max(math.hypot(x, y) for x, y in self.outline())

    def edge_distance(self, x: float, y: float, bearing: float) -> float:
        """m from ``(x, y)`` on the body along ``bearing`` (radians) to its edge (0
        for a point on or outside the edge)."""
        distance = _outline_distance(self.outline(), x, y, bearing)
        return 0.0 if math.isinf(distance) else distance

    def edge_point(self, bearing: float) -> tuple[float, float]:
        """Where a ray from the centre of rotation at ``bearing`` leaves the body."""
        r = self.edge_distance(0.0, 0.0, bearing)
        return r * math.cos(bearing), r * math.sin(bearing)

    def sonar_to_edge(self, index: int) -> float:
        """m from sonar ``index`` along its bearing to the body's edge: how much of
        its reading is body rather than clearance."""
        s = self.sonars[index]
        return self.edge_distance(s.x, s.y, s.bearing)

    # -- what the rest of the library derives ------------------------------------------

    def robot_limits(self) -> RobotLimits:
        """The :class:`~commanding_sensors.robot.RobotLimits` the server checks every
        command against at submit."""
        lim = self.limits
        return RobotLimits(
            max_speed=lim.max_linear,
            max_angular=lim.max_angular,
            min_turn=lim.min_turn_deg,
            max_turn=lim.max_turn_deg,
        )


def shipped_descriptions() -> tuple[str, ...]:
    """The names of the descriptions that ship with the library."""
    folder = resources.files(__package__).joinpath("descriptions")
    return tuple(
        sorted(p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml"))
    )


_CACHE: dict[str, RobotDescription] = {}


def load_description(name_or_path: str | Path) -> RobotDescription:
    """A shipped description by name (``"labmate"``, ``"p3dx"``), or the one in the
    TOML file at a path (anything with a ``/`` or ending in ``.toml``).  Shipped
    ones are read once and shared (they are immutable)."""
    text = str(name_or_path)
    if isinstance(name_or_path, Path) or text.endswith(".toml") or "/" in text or "\\" in text:
        return RobotDescription.from_toml(name_or_path)
    if text not in _CACHE:
        shipped = shipped_descriptions()
        if text not in shipped:
            raise DescriptionError(
                f"robot description {text!r}: not a shipped one ({', '.join(shipped)}) "
                "nor a path to a .toml file"
            )
        resource = resources.files(__package__).joinpath("descriptions", f"{text}.toml")
        data = tomllib.loads(resource.read_text(encoding="utf-8"))
        _CACHE[text] = RobotDescription.load(data, f"{text}.toml")
    return _CACHE[text]
