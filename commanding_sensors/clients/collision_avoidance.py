"""Collision avoidance: a commanding sensor over the four sonar logical sensors,
driven by the paper's Table 1 as data.

:Reads: every frame of the sensing task: LS-LEFT, LS-RIGHT, LS-FRWD, LS-BKWD (the
    sonar ring, infrared as their alternate), the motion state, the bumpers.
:Commands: at priority **1** (the highest): the table's STOP / GO-FRWD / GO-BKWD /
    TURN-LEFT / TURN-RIGHT; RESET on its first frame once attached (as in the
    paper's log); during bumper recovery, a slow move away from the contact.
:Status: always running (a reflex has no end).

T is :class:`~commanding_sensors.sensors.ReactionSensors` (ranges -> ``c``/``f``
with hysteresis), F is a :class:`DecisionTable` (``c``/``f`` and motion -> a
command name).  No reaction is defined while rotating (there is always room to
rotate) or stopped, except bumper recovery.

**TURN-L/R** (the table's "either turn") resolves by this rule: turn towards the
side with more room (the larger of the LS-LEFT and LS-RIGHT ranges); when the two
differ by less than ``either_margin`` keep the turn chosen last, so a robot facing
a wall keeps turning one way instead of dithering; at first, the table's
``either`` (TURN-LEFT by default).  :meth:`DecisionTable.decide` alone applies
``prefer`` if given, else ``either``.  When neither side sees anything (a ring of
short-range sensors, the Create 2's light bumpers, whose side sensors reach 0.2
m), the sides have no room to compare: then the two halves of the way ahead are
compared the same way (:class:`FrontHalves`: the nearest reading of LS-FRWD's
sensors looking left of straight ahead against those looking right), so the
robot turns away from what it saw, not into it (a wall's end seen by a front
right sensor, the last turn right).

**What the infrared saw ahead** (a robot whose LS-FRWD has no sonar: the Create
2): narrow beams with gaps between them leave a wall's end unseen while the robot
drives straight at it (the simulated light bumpers are one ray each; between the
centre and front ones a band of the body's width is in no beam's sweep), and
it reaches the bumper.  It was seen, though, a moment before, by a side sensor
or while the robot turned.  So :class:`SeenAhead` keeps the points the infrared
saw in the last ``memory`` seconds, in the odometry frame, and one that lies in
the body's path ahead within the infrared's reach makes LS-FRWD read close (at
the range the infrared would give) and counts for the halves of the way ahead.

Besides Table 1, each a pure function a test can call: :func:`either_turn` (the
TURN-L/R rule), :func:`shift_return` (a *shift*: a close side with the way ahead
clear gives a turn of ``shift_angle`` away from it and, once that side clears, a
turn back), :func:`centring_turn` (in a narrow passage, both sides close, a small
turn away from the nearer side now and then) and :func:`contact_response`.

**Backing off**: when Table 1 backs off a wall met square on (GO-BKWD: the way
ahead and both sides close), it keeps backing while the way ahead is still close
(the table has nothing to say then, and the lower priorities would drive the
robot forward again before a slowly braking robot has even reversed), then turns
as TURN-L/R does.

**Bumper recovery** (see :mod:`commanding_sensors.sensing` for the release
policy): stopped with bumpers pressed, a contact on the front half (on the
LABMATE bumpers 0, 1, 6, 7; on any robot those its description puts ahead of the
centre) backs away (GO-BKWD), one on the rear half (2, 3, 4, 5) moves forward, both
halves: STOP (a deadlock that needs outside help).

**Cliffs** (a robot with cliff sensors, the Create 2): a drop-off seen by a cliff
sensor is an obstacle in that sensor's direction.  :func:`cliffs_as_obstacles`
makes each logical sensor whose quarter holds a cliff sensor that sees one read
close, at range 0 (the closest possible), before anything else looks at the
distances: a front cliff blocks the way ahead and Table 1 turns as at a wall, a
side one makes that side close.  But Table 1 alone does not keep the wheels on
the floor: a cliff sensor sees the edge at the body's edge, a turn begun while
still braking towards it swings a wheel over it, and a shift away from a side
cliff can keep converging on it.  So a drop-off seen is first backed away from,
as a bumper contact is, then turned away from once no cliff sensor sees it
(:func:`cliff_response`).  Which cliff sensors look into which quarter
(:class:`CliffSectors`) comes from their bearings in the description.  A frame
without cliff readings (the LABMATE, the Pioneer) is read as before.

The geometry (which sonars make each logical sensor, which bumpers are at the
front, which cliff sensors look where) comes from the robot's description
(default: the LABMATE).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Any, Literal, NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..body import to_world
from ..commands import Command, CommandName
from ..description import RobotDescription, Sector, SensorKind, load_description
from ..frames import Behaviour, Frame
from ..robot import BumperState, Motion
from ..sensors import (
    ConfigError,
    Distance,
    Distances,
    ReactionConfig,
    ReactionSensors,
    SensorFailed,
)
from ..sensors.errors import explain, read_toml

__all__ = [
    "PRIORITY",
    "AvoidanceConfig",
    "BumperHalves",
    "CliffSectors",
    "CollisionAvoidance",
    "DecisionTable",
    "FrontHalves",
    "Row",
    "SeenAhead",
    "centring_turn",
    "cliff_response",
    "cliffs_as_obstacles",
    "contact_response",
    "either_turn",
    "shift_return",
]

PRIORITY = 1
NAME = "Collision Avoidance"

Label = Literal["c", "f"]
Pattern = Literal["c", "f", "any"]
Action = Literal["STOP", "GO-FRWD", "GO-BKWD", "TURN-LEFT", "TURN-RIGHT", "TURN-L/R", "-"]
Turn = Literal["TURN-LEFT", "TURN-RIGHT"]
EITHER = "TURN-L/R"
NONE = "-"
_FIELDS = ("d_left", "d_right", "d_frwd", "d_bkwd", "forward", "backward")
_LABELS = ("c", "f")


class Row(BaseModel):
    """One row of the decision function: four patterns, an action per motion."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    d_left: Pattern
    d_right: Pattern
    d_frwd: Pattern
    d_bkwd: Pattern
    forward: Action
    backward: Action

    @model_validator(mode="before")
    @classmethod
    def _from_list(cls, data: Any) -> Any:
        if isinstance(data, list | tuple):
            if len(data) != len(_FIELDS):
                raise ValueError(f"a row as a list needs {len(_FIELDS)} items {_FIELDS}")
            return dict(zip(_FIELDS, data, strict=True))
        return data

    def matches(self, key: tuple[str, str, str, str]) -> bool:
        patterns = (self.d_left, self.d_right, self.d_frwd, self.d_bkwd)
        return all(p == "any" or p == k for p, k in zip(patterns, key, strict=True))


class _TableFile(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    either: Turn = "TURN-LEFT"
    rows: Annotated[list[Row], Field(min_length=1)]


_PAPER_ROWS: list[tuple[str, ...]] = [
    # d_left d_right d_frwd d_bkwd  moving FORWARD  moving BACKWARD
    ("c", "c", "c", "c", "STOP", "STOP"),
    ("c", "c", "c", "f", "GO-BKWD", "-"),
    ("c", "c", "f", "c", "-", "GO-FRWD"),
    ("c", "c", "f", "f", "-", "-"),
    ("c", "f", "any", "any", "TURN-RIGHT", "TURN-LEFT"),
    ("f", "c", "any", "any", "TURN-LEFT", "TURN-RIGHT"),
    ("f", "f", "c", "c", "TURN-L/R", "TURN-L/R"),
    ("f", "f", "c", "f", "TURN-L/R", "-"),
    ("f", "f", "f", "c", "-", "TURN-L/R"),
    ("f", "f", "f", "f", "-", "-"),
]


def _action(action: str) -> CommandName | str | None:
    """A table entry compiled: ``None`` for no command, ``TURN-L/R`` as is (it is
    resolved per frame), anything else its :class:`CommandName`."""
    if action == NONE:
        return None
    return action if action == EITHER else CommandName(action)


class DecisionTable:
    """Table 1 as data: which command for ``(d_left, d_right, d_frwd, d_bkwd)`` and
    the motion.  Built from rows with patterns (``"any"`` matches both); checked
    when built: every one of the 16 combinations must be covered, and rows that
    cover the same combination must agree.  Compiled to a lookup table."""

    def __init__(self, rows: Sequence[Row], either: Turn = "TURN-LEFT", source: str = "<table>"):
        self.rows = tuple(rows)
        self.either: Turn = either
        self.source = source
        self._lookup: dict[tuple[str, ...], CommandName | str | None] = {}
        origin: dict[tuple[str, ...], int] = {}
        for labels in itertools.product(_LABELS, repeat=4):
            key = (labels[0], labels[1], labels[2], labels[3])
            where = "d_left={}, d_right={}, d_frwd={}, d_bkwd={}".format(*key)
            hits = [i for i, row in enumerate(self.rows) if row.matches(key)]
            if not hits:
                raise ConfigError(f"{source}: entry rows: no row covers {where}")
            for motion in ("forward", "backward"):
                for i in hits:
                    action = getattr(self.rows[i], motion)
                    full = (*key, motion)
                    if full in origin and self._lookup[full] != _action(action):
                        j = origin[full]
                        raise ConfigError(
                            f"{source}: entries rows[{j}] and rows[{i}] contradict for {where}, "
                            f"moving {motion}: {getattr(self.rows[j], motion)} vs {action}"
                        )
                    origin.setdefault(full, i)
                    self._lookup[full] = _action(action)

    @classmethod
    def paper(cls) -> DecisionTable:
        """Table 1 as ``NOTES.md`` reads it (turn away from the close side)."""
        return cls.load({"rows": [list(r) for r in _PAPER_ROWS]}, source="Table 1")

    @classmethod
    def load(cls, data: dict[str, Any], source: str = "<table>") -> DecisionTable:
        """From data (``{"either": ..., "rows": [...]}``; a row is a mapping with
        the fields of :class:`Row` or a list of six in that order)."""
        try:
            spec = _TableFile.model_validate(data)
        except ValidationError as error:
            raise explain(source, error) from None
        return cls(spec.rows, spec.either, source)

    @classmethod
    def from_toml(cls, path: str | Path) -> DecisionTable:
        return cls.load(read_toml(path), str(path))

    def decide(
        self,
        d_left: str,
        d_right: str,
        d_frwd: str,
        d_bkwd: str,
        motion: str,
        prefer: Turn | CommandName | None = None,
    ) -> CommandName | None:
        """The command's name (``CommandName.TURN_LEFT``, ...) or ``None`` for no command.
        ``motion`` is ``"forward"`` or ``"backward"`` (anything else: ``None``, no
        reaction is defined).  ``TURN-L/R`` becomes ``prefer``, else ``either``."""
        if motion not in ("forward", "backward"):
            return None
        try:
            action = self._lookup[(d_left, d_right, d_frwd, d_bkwd, motion)]
        except KeyError:
            raise ValueError(
                f"distances must be 'c' or 'f', got {(d_left, d_right, d_frwd, d_bkwd)}"
            ) from None
        if action is None or isinstance(action, CommandName):
            return action
        return CommandName(prefer or self.either)  # TURN-L/R

    def __repr__(self) -> str:
        return f"DecisionTable({len(self.rows)} rows, from {self.source})"


class AvoidanceConfig(BaseModel):
    """Speeds and angles of the commands collision avoidance issues."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    turn_angle: Annotated[float, Field(gt=0, le=180)] = 20.0
    """degrees per TURN-LEFT / TURN-RIGHT when the way ahead is blocked"""
    shift_angle: Annotated[float, Field(gt=0, le=90)] = 12.0
    """degrees of the two turns of a shift (see the module's docstring)"""
    return_fraction: Annotated[float, Field(gt=0, le=1)] = 0.8
    """the turn back of a shift is this fraction of the first turn: the rest steers
    the heading away from the side that was close, which cancels a drifting heading
    over several shifts"""
    max_shift: Annotated[float, Field(gt=0)] = 3.0
    """s: a shift ends (turns back) after this long at the latest"""
    speed: Annotated[float, Field(gt=0)] = 0.2
    """m/s of its GO-FRWD / GO-BKWD"""
    recovery_speed: Annotated[float, Field(gt=0)] = 0.1
    """m/s when backing away from a bumper contact"""
    either_margin: Annotated[float, Field(ge=0)] = 0.1
    """m: sides closer than this in range count as equal for TURN-L/R"""
    centre_margin: Annotated[float, Field(gt=0)] = 0.12
    """m: in a narrow passage (both sides close, the way ahead clear) a side this
    much nearer than the other is turned away from, by ``centre_angle``"""
    centre_angle: Annotated[float, Field(gt=0, le=45)] = 5.0
    """degrees of a centring turn"""
    centre_period: Annotated[float, Field(gt=0)] = 1.5
    """s between two centring turns"""
    take_back_turns: bool = False
    """in a corridor: a Table 1 turn made during a shift, the same way as the
    shift, is taken back with the shift's turn back once the side has cleared.
    Near a cross wall the side sonars see it at a slant, and two shifts with a
    table turn between them add up to a heading that aims the robot at a
    doorway's post (experiment 1, seed 12: 40 degrees)."""
    memory: Annotated[float, Field(ge=0)] = 3.0
    """s the points the infrared saw are kept (:class:`SeenAhead`), for a robot
    whose LS-FRWD has no sonar; 0: not kept"""
    reset_first: bool = True


_OPPOSITE = {
    CommandName.TURN_LEFT: CommandName.TURN_RIGHT,
    CommandName.TURN_RIGHT: CommandName.TURN_LEFT,
}
_FRONT_BUMPERS = frozenset({0, 1, 6, 7})
_REAR_BUMPERS = frozenset({2, 3, 4, 5})
_RIGHT_BUMPERS = frozenset({4, 5, 6, 7})


class BumperHalves(NamedTuple):
    """Which bumpers are on the front half, the rear half and the right half of a
    body (the defaults: the LABMATE's)."""

    front: frozenset[int] = _FRONT_BUMPERS
    rear: frozenset[int] = _REAR_BUMPERS
    right: frozenset[int] = _RIGHT_BUMPERS

    @classmethod
    def of(cls, description: RobotDescription) -> BumperHalves:
        """By where each bumper's probes are on average: ahead of the centre or
        behind it, to the right of it or not."""
        front: set[int] = set()
        rear: set[int] = set()
        right: set[int] = set()
        for i, bumper in enumerate(description.bumpers):
            points = [origin for origin, _ in bumper.probes()]
            x = sum(p[0] for p in points) / len(points)
            y = sum(p[1] for p in points) / len(points)
            (front if x > 0 else rear).add(i)
            if y < 0:
                right.add(i)
        return cls(frozenset(front), frozenset(rear), frozenset(right))


_LABMATE_HALVES = BumperHalves()


class CliffSectors(NamedTuple):
    """Which cliff sensors (by index) look into the quarter of each logical sensor
    (the defaults: none, the LABMATE's)."""

    left: frozenset[int] = frozenset()
    right: frozenset[int] = frozenset()
    frwd: frozenset[int] = frozenset()
    bkwd: frozenset[int] = frozenset()
    rightward: frozenset[int] = frozenset()
    """those to the right of the centre line (a drop-off there is turned away from
    to the left)"""

    @classmethod
    def of(cls, description: RobotDescription) -> CliffSectors:
        """By each cliff sensor's bearing (one on a quarter's edge is in both)."""
        quarters = (Sector.LEFT, Sector.RIGHT, Sector.FRONT, Sector.BACK)
        left, right, frwd, bkwd = (
            frozenset(description.sector(SensorKind.CLIFF, q)) for q in quarters
        )
        rightward = frozenset(i for i, s in enumerate(description.cliffs) if s.y < 0)
        return cls(left, right, frwd, bkwd, rightward)


class FrontHalves(NamedTuple):
    """LS-FRWD's sensors (by index) that look to the left of straight ahead and
    those that look to the right (one looking straight ahead is in both): sonars,
    or the infrared for a group without sonars."""

    left: tuple[int, ...]
    right: tuple[int, ...]
    sonar: bool
    """the indices are sonars (else infrared sensors)"""

    @classmethod
    def of(cls, sensors: ReactionSensors, description: RobotDescription) -> FrontHalves:
        group = sensors.config.frwd
        sonar = bool(group.sonars)
        kind = description.sonars if sonar else description.infrared
        indices = group.sonars if sonar else group.infrared
        bearings = [
            (i, math.remainder(kind[i].bearing_deg, 360.0)) for i in indices if i < len(kind)
        ]
        left = tuple(i for i, b in bearings if b >= 0)
        right = tuple(i for i, b in bearings if b <= 0)
        return cls(left, right, sonar)

    def room(self, frame: Frame) -> tuple[float, float]:
        """The nearest reading on the left half and on the right half (``inf``:
        nothing seen there, or no scan; invalid readings are skipped)."""
        scan = frame.sonar if self.sonar else frame.infrared
        if scan is None or not scan.ranges:
            return math.inf, math.inf
        ranges = scan.ranges

        def nearest(indices: tuple[int, ...]) -> float:
            valid = [ranges[i] for i in indices if i < len(ranges) and ranges[i] >= 0]
            return min(valid, default=math.inf)  # nan fails >= 0: skipped

        return nearest(self.left), nearest(self.right)


class SeenAhead:
    """The points the infrared sensors saw in the last ``memory`` seconds (in the
    odometry frame, at most ``frames`` frames of them), and which of them lie in
    the body's path ahead: within ``radius`` of the line the centre moves along,
    at most ``reach`` ahead of the body's front edge (a round body's)."""

    def __init__(
        self, description: RobotDescription, memory: float, reach: float, frames: int = 256
    ) -> None:
        irs = description.infrared
        self.memory = memory
        self.reach = reach
        self.radius = description.radius
        self._origins = np.array([(s.x, s.y) for s in irs], dtype=np.float64).reshape(-1, 2)
        bearings = np.array([s.bearing for s in irs], dtype=np.float64)
        self._directions = np.stack([np.cos(bearings), np.sin(bearings)], axis=-1)
        self._seen: deque[tuple[float, np.ndarray]] = deque(maxlen=frames)

    def clear(self) -> None:
        self._seen.clear()

    def note(self, frame: Frame) -> None:
        """Keep what ``frame``'s infrared saw (nothing without a scan and a state)."""
        scan, state = frame.infrared, frame.state
        if scan is None or state is None or len(scan.ranges) != len(self._origins):
            return
        ranges = np.asarray(scan.ranges, dtype=np.float64)
        hit = np.isfinite(ranges) & (ranges >= 0)
        if hit.any():
            local = self._origins[hit] + ranges[hit, None] * self._directions[hit]
            self._seen.append((frame.time, to_world(state.pose, local)))
        while self._seen and frame.time - self._seen[0][0] > self.memory:
            self._seen.popleft()

    def ahead(self, frame: Frame) -> tuple[float, float]:
        """How far the nearest point kept lies ahead of the front edge on the left
        half of the path and on the right half (``inf``: none within ``reach``)."""
        state = frame.state
        if state is None or not self._seen:
            return math.inf, math.inf
        x0, y0, heading = state.pose
        points = np.concatenate([p for _, p in self._seen]) - (x0, y0)
        local = to_world((0.0, 0.0, -heading), points)
        x, y = local[:, 0], local[:, 1]
        inside = (x > 0) & (np.abs(y) < self.radius)
        gap = x[inside] - np.sqrt(self.radius**2 - y[inside] ** 2)
        near = gap <= self.reach
        gap, side = gap[near], y[inside][near]
        left, right = gap[side >= 0], gap[side <= 0]
        return (
            float(left.min()) if left.size else math.inf,
            float(right.min()) if right.size else math.inf,
        )


CLIFF_DISTANCE = Distance("c", 1.0, 0.0, 0.0)
"""What a logical sensor reads with a drop-off in its quarter: close, at range 0."""


# -- the decisions besides Table 1, as pure functions ---------------------------------


def either_turn(left: float, right: float, margin: float) -> CommandName | None:
    """TURN-L/R: towards the side with more room (``left`` and ``right`` are the
    LS-LEFT and LS-RIGHT ranges); ``None`` when they differ by less than
    ``margin`` (or are both infinite): keep the turn chosen last."""
    if abs(left - right) >= margin:  # inf - inf is nan: None
        return CommandName.TURN_LEFT if left > right else CommandName.TURN_RIGHT
    return None


def shift_return(trigger: str, other: str, elapsed: float, config: AvoidanceConfig) -> float | None:
    """A shift under way, given the labels of the side that was close
    (``trigger``) and of the other, ``elapsed`` seconds after it began: ``None``
    while it goes on, else the fraction of its turn to turn back (cleared: keep a
    little of the turn; both sides close, a narrow passage begins, or too long:
    undo it all)."""
    if trigger == "c" and other == "f" and elapsed < config.max_shift:
        return None
    return config.return_fraction if trigger == "f" and other == "f" else 1.0


def centring_turn(left: float, right: float, margin: float) -> CommandName | None:
    """In a narrow passage: the turn away from the side nearer by ``margin`` or
    more; ``None`` when near enough the middle (or a side reads nothing)."""
    if not (math.isfinite(left) and math.isfinite(right)) or abs(left - right) < margin:
        return None
    return CommandName.TURN_LEFT if left > right else CommandName.TURN_RIGHT


def cliffs_as_obstacles(
    distances: Distances, seen: Sequence[bool], sectors: CliffSectors
) -> Distances:
    """``distances`` with each logical sensor whose quarter holds a cliff sensor
    that sees a drop-off (``seen[i]``: cliff sensor ``i``) read as
    :data:`CLIFF_DISTANCE`, blocked: Table 1 then reacts as to a wall there."""
    seeing = {i for i, s in enumerate(seen) if s}
    if not seeing:
        return distances

    def read(group: frozenset[int], distance: Distance) -> Distance:
        return CLIFF_DISTANCE if group & seeing else distance

    return replace(
        distances,
        left=read(sectors.left, distances.left),
        right=read(sectors.right, distances.right),
        frwd=read(sectors.frwd, distances.frwd),
        bkwd=read(sectors.bkwd, distances.bkwd),
    )


def cliff_response(
    seen: Sequence[bool], sectors: CliffSectors
) -> tuple[CommandName, CommandName] | None:
    """A drop-off seen: the move away from it (GO-FRWD from one behind, GO-BKWD from
    one anywhere else, STOP for both) and the turn away from its side once clear,
    as for a bumper contact; ``None``: no drop-off seen.  A cliff sensor sees the
    edge at the body's edge, so the robot backs off before it turns: a turn begun
    while still braking towards the edge would swing a wheel over it, and a side
    cliff only turned from (a shift) can keep converging.  Only the cliff sensors
    ``sectors`` places count."""
    placed = sectors.left | sectors.right | sectors.frwd | sectors.bkwd
    seeing = {i for i, s in enumerate(seen) if s} & placed
    if not seeing:
        return None
    behind, elsewhere = bool(seeing & sectors.bkwd), bool(seeing - sectors.bkwd)
    away = CommandName.TURN_LEFT if seeing & sectors.rightward else CommandName.TURN_RIGHT
    if behind and elsewhere:
        return CommandName.STOP, away
    return (CommandName.GO_FRWD if behind else CommandName.GO_BKWD), away


def contact_response(
    pressed: Sequence[bool], halves: BumperHalves = _LABMATE_HALVES
) -> tuple[CommandName, CommandName]:
    """Bumper recovery: the move away from the contact (GO-BKWD from the front
    half, GO-FRWD from the rear half, STOP when both halves touch) and the turn
    away from its side once clear."""
    touching = {i for i, p in enumerate(pressed) if p}
    front, rear = bool(touching & halves.front), bool(touching & halves.rear)
    away = CommandName.TURN_LEFT if touching & halves.right else CommandName.TURN_RIGHT
    if front and not rear:
        return CommandName.GO_BKWD, away
    if rear and not front:
        return CommandName.GO_FRWD, away
    return CommandName.STOP, away


class _Shift(NamedTuple):
    side: str  # "left" or "right": the side that was close
    back: CommandName  # the turn that ends it
    since: float
    extra: float = 0.0  # degrees Table 1 turned the same way during it (taken back too)


class CollisionAvoidance(Behaviour):
    """The collision-avoidance client (a commanding sensor): ``react(frame)``.

    Each frame goes through five pieces, the first with something to say wins:
    bumper recovery, then a back-off under way, then (moving, nothing ahead) a
    shift under way or the centring of a narrow passage, then Table 1.  ``description`` is the robot
    (default: the LABMATE): the logical sensors group its sonars (a
    :class:`ReactionConfig` given is checked against them), its bumpers are
    sorted into halves and its cliff sensors into quarters.
    """

    def __init__(
        self,
        table: DecisionTable | None = None,
        sensors: ReactionSensors | ReactionConfig | None = None,
        config: AvoidanceConfig | None = None,
        name: str = NAME,
        priority: int = PRIORITY,
        description: RobotDescription | None = None,
    ) -> None:
        self.table = table or DecisionTable.paper()
        self.sensors = (
            sensors
            if isinstance(sensors, ReactionSensors)
            else ReactionSensors(sensors, description)
        )
        self.halves = BumperHalves.of(description) if description else _LABMATE_HALVES
        self.front = FrontHalves.of(self.sensors, description or load_description("labmate"))
        self.config = config or AvoidanceConfig()
        sensors_config = self.sensors.config
        self.seen_ahead = (
            SeenAhead(description, self.config.memory, sensors_config.infrared_reach)
            if description is not None
            and description.infrared
            and not self.front.sonar
            and self.config.memory > 0
            else None
        )
        """what the infrared saw, for a robot without front sonar (else ``None``)"""
        self.cliff_sectors = CliffSectors.of(description) if description else CliffSectors()
        self.name = name
        self.priority = priority
        self.fired = 0
        """how many times Table 1 gave a command"""
        self.on_attach()

    def on_attach(self) -> None:
        """Called when attached (and once when made, for a reactor fed by hand):
        it starts afresh, with RESET on its next frame if ``reset_first``."""
        self._reset_pending = self.config.reset_first
        self.distances: Distances | None = None
        """the last frame's four distances (for printing and tests)"""
        self._last_turn: CommandName | None = None
        self._shift: _Shift | None = None
        self._rotated_at = -1.0
        self._contact: CommandName | None = None  # the turn away from the last contact
        self._backing = False  # backing off a wall met square on (see _back_off)
        self._centred_at = -math.inf
        self._front_room = (math.inf, math.inf)
        if self.seen_ahead is not None:
            self.seen_ahead.clear()

    def prefer(self, distances: Distances) -> CommandName:
        """The TURN-L/R rule (see the module's docstring)."""
        left, right, margin = distances.left.range, distances.right.range, self.config.either_margin
        turn = either_turn(left, right, margin)
        if turn is None and left == right == math.inf:  # the sides see nothing: the front
            turn = either_turn(*self._front_room, margin)
        if turn is not None:
            self._last_turn = turn
        return self._last_turn or CommandName(self.table.either)

    def react(self, frame: Frame) -> Command | None:
        if self._reset_pending:
            self._reset_pending = False
            return Command.reset()
        try:
            distances = self.sensors.read(frame)
        except SensorFailed:
            self.distances = None
            return Command.stop()  # blind: stand still
        motion = frame.motion
        self._front_room = self.front.room(frame)
        if self.seen_ahead is not None:
            distances = self._with_seen_ahead(distances, frame)
        cliff_clear = True
        if frame.cliffs is not None:
            distances = cliffs_as_obstacles(distances, frame.cliffs.seen, self.cliff_sectors)
            response = cliff_response(frame.cliffs.seen, self.cliff_sectors)
            if response is not None and motion is not Motion.ROTATING:
                self.distances = distances
                move, self._contact = response
                return self._command(move, self.config.recovery_speed)
            cliff_clear = not frame.cliffs.any
        self.distances = distances
        recovery = self._contact_recovery(frame.bumpers, motion, cliff_clear)
        if recovery is not None:
            return recovery
        if motion is Motion.ROTATING:
            self._rotated_at = frame.time
        if motion is not Motion.FORWARD and motion is not Motion.BACKWARD:
            self._backing = False
            return None  # rotating (there is always room) or stopped
        backing = self._back_off(distances, motion)
        if backing is not None:
            return backing
        left, right, frwd, bkwd = distances.labels
        blocked = (frwd if motion is Motion.FORWARD else bkwd) == "c"
        if not blocked:
            if not self._sides_trusted(frame):
                return None
            if self._shift is not None:
                return self._shift_step(left, right, frame.time)
            centring = self._centre(distances, motion, frame.time)
            if centring is not None:
                return centring
        return self._table_1(distances, motion, blocked, frame.time)

    def _with_seen_ahead(self, distances: Distances, frame: Frame) -> Distances:
        """``distances`` with LS-FRWD close if a point the infrared saw lies in the
        path within reach (see :class:`SeenAhead`); the halves of the way ahead
        count it too."""
        assert self.seen_ahead is not None
        self.seen_ahead.note(frame)
        left, right = self.seen_ahead.ahead(frame)
        self._front_room = (min(left, self._front_room[0]), min(right, self._front_room[1]))
        nearest = min(left, right) + self.sensors.config.infrared_offset
        frwd = distances.frwd
        if nearest >= frwd.range or nearest > self.sensors.config.frwd.close:
            return distances
        return replace(distances, frwd=Distance("c", 1.0, nearest, 0.0))

    def _contact_recovery(
        self, bumpers: BumperState | None, motion: Motion | None, cliff_clear: bool = True
    ) -> Command | None:
        """Stopped against something: move away from it; backed off it (or off a
        drop-off: ``cliff_clear``): turn away from its side (so that the way back to
        the goal does not run into the same corner again).  ``None``: no contact to
        recover from."""
        if bumpers is None:
            return None
        if motion is Motion.STOPPED and any(bumpers.pressed):
            move, self._contact = contact_response(bumpers.pressed, self.halves)
            return self._command(move, self.config.recovery_speed)
        if self._contact is not None and not any(bumpers.pressed) and cliff_clear:
            away, self._contact = self._contact, None
            if motion is Motion.BACKWARD:
                return self._turn(away, self.config.turn_angle)
        return None

    def _back_off(self, distances: Distances, motion: Motion) -> Command | None:
        """Backing off a wall met square on (Table 1's GO-BKWD: the way ahead and
        both sides close): Table 1 has nothing to say while backing with the way
        ahead still close, so the lower priorities would drive the robot forward
        again before it has even stopped (a robot that brakes slowly never backs
        off at all, and creeps into the wall).  So keep backing until the way ahead
        is clear, then turn as TURN-L/R does.  ``None``: not backing off (or the way
        behind is close: Table 1 takes over)."""
        if not self._backing:
            return None
        if motion is not Motion.BACKWARD or distances.bkwd.label == "c":
            self._backing = False
            return None
        if distances.frwd.label == "c":
            return Command.go_backward(self.config.speed)
        self._backing = False
        return self._turn(self.prefer(distances), self.config.turn_angle)

    def _sides_trusted(self, frame: Frame) -> bool:
        """False for a scan fired (partly) while turning: the sides are not to be
        trusted yet."""
        scan = frame.sonar
        if scan is not None and not scan.times:  # no sonar ring (a Create 2): infrared only
            return frame.time > self._rotated_at
        return scan is not None and scan.times[0] > self._rotated_at

    def _shift_step(self, left: str, right: str, now: float) -> Command | None:
        """A shift under way (a turn away from a close side with the way ahead
        clear): nothing until it ends, then the turn back (:func:`shift_return`),
        except after ``max_shift`` with that side still close: turning back would
        aim the robot at what it is shifting away from (a converging wall), so the
        shift ends where it is."""
        shift = self._shift
        assert shift is not None
        trigger, other = (left, right) if shift.side == "left" else (right, left)
        part = shift_return(trigger, other, now - shift.since, self.config)
        if part is None:
            return None
        self._shift = None
        if trigger == "c" and other == "f":
            return None  # too long, and that side still close: do not turn back into it
        cleared = trigger == "f" and other == "f"  # only then is the table's turn undone
        return self._turn(shift.back, (self.config.shift_angle + cleared * shift.extra) * part)

    def _centre(self, distances: Distances, motion: Motion, now: float) -> Command | None:
        """In a narrow passage (moving forward, both sides close, the way ahead
        clear) Table 1 has nothing to say: keep to the middle by a small turn away
        from the nearer side, now and then."""
        cfg = self.config
        narrow = motion is Motion.FORWARD and distances.left.label == distances.right.label == "c"
        if not narrow or now - self._centred_at < cfg.centre_period:
            return None
        turn = centring_turn(distances.left.range, distances.right.range, cfg.centre_margin)
        if turn is None:
            return None
        self._centred_at = now
        return self._turn(turn, cfg.centre_angle)

    def _table_1(
        self, distances: Distances, motion: Motion, blocked: bool, now: float
    ) -> Command | None:
        """Table 1's command; a turn for a close side with the way ahead clear
        begins a shift."""
        left, right, frwd, bkwd = distances.labels
        prefer = self.prefer(distances) if left == right else None
        shift, keep = self._shift, self.config.take_back_turns
        if not keep:
            self._shift = None  # an obstacle ahead: the table takes over
        name = self.table.decide(left, right, frwd, bkwd, motion.value, prefer)
        if name is None:
            return None
        self.fired += 1
        self._backing = blocked and motion is Motion.FORWARD and name is CommandName.GO_BKWD
        if not blocked and left != right and name in _OPPOSITE:
            self._shift = _Shift("left" if left == "c" else "right", _OPPOSITE[name], now)
            return self._turn(name, self.config.shift_angle)
        if keep and shift is not None:
            if name in _OPPOSITE and name is not shift.back:
                # the table turns the same way as the shift: taken back with it
                self._shift = shift._replace(extra=shift.extra + self.config.turn_angle)
            else:
                self._shift = None  # any other obstacle ahead: the table takes over
        return self._command(name, self.config.speed)

    def _turn(self, name: CommandName, angle: float) -> Command:
        self._last_turn = name
        if name is CommandName.TURN_LEFT:
            return Command.turn_left(angle)
        return Command.turn_right(angle)

    def _command(self, name: CommandName, speed: float) -> Command:
        """``name`` as a command: a turn by ``turn_angle``, a move at ``speed``."""
        if name in _OPPOSITE:
            return self._turn(name, self.config.turn_angle)
        if name is CommandName.GO_FRWD:
            return Command.go_forward(speed)
        if name is CommandName.GO_BKWD:
            return Command.go_backward(speed)
        return Command.stop()
