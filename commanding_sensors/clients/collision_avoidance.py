"""Collision avoidance: a commanding sensor over the four sonar logical sensors,
driven by the paper's Table 1 as data.

:Reads: every frame of the sensing task: LS-LEFT, LS-RIGHT, LS-FRWD, LS-BKWD (the
    sonar ring, infrared as their alternate), the motion state, the bumpers.
:Commands: at priority **1** (the highest): the table's STOP / GO-FRWD / GO-BKWD /
    TURN-LEFT / TURN-RIGHT; RESET on its first frame (as in the paper's log);
    during bumper recovery, a slow move away from the contact.

T is :class:`~commanding_sensors.sensors.ReactionSensors` (ranges -> ``c``/``f``
with hysteresis), F is a :class:`DecisionTable` (``c``/``f`` and motion -> a
command name).  No reaction is defined while rotating (there is always room to
rotate) or stopped, except bumper recovery.

**TURN-L/R** (the table's "either turn") resolves by this rule: turn towards the
side with more room (the larger of the LS-LEFT and LS-RIGHT ranges); when the two
differ by less than ``either_margin`` keep the turn chosen last, so a robot facing
a wall keeps turning one way instead of dithering; at first, the table's
``either`` (TURN-LEFT by default).  :meth:`DecisionTable.decide` alone applies
``prefer`` if given, else ``either``.

**Bumper recovery** (see :mod:`commanding_sensors.sensing` for the release
policy): stopped with bumpers pressed, a contact on the front half (bumpers 0, 1,
6, 7) backs away (GO-BKWD), one on the rear half (2, 3, 4, 5) moves forward, both
halves: STOP (a deadlock that needs outside help).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..commands import Command
from ..frames import Frame
from ..robot import Motion
from ..sensors import ConfigError, Distances, ReactionConfig, ReactionSensors, SensorFailed
from ..sensors.errors import explain, read_toml

__all__ = [
    "PRIORITY",
    "AvoidanceConfig",
    "CollisionAvoidance",
    "DecisionTable",
    "Row",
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


class DecisionTable:
    """Table 1 as data: which command for ``(d_left, d_right, d_frwd, d_bkwd)`` and
    the motion.  Built from rows with patterns (``"any"`` matches both); checked
    when built: every one of the 16 combinations must be covered, and rows that
    cover the same combination must agree.  Compiled to a lookup table."""

    def __init__(self, rows: Sequence[Row], either: Turn = "TURN-LEFT", source: str = "<table>"):
        self.rows = tuple(rows)
        self.either: Turn = either
        self.source = source
        self._lookup: dict[tuple[str, ...], str | None] = {}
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
                    if full in origin and self._lookup[full] != (
                        None if action == NONE else action
                    ):
                        j = origin[full]
                        raise ConfigError(
                            f"{source}: entries rows[{j}] and rows[{i}] contradict for {where}, "
                            f"moving {motion}: {getattr(self.rows[j], motion)} vs {action}"
                        )
                    origin.setdefault(full, i)
                    self._lookup[full] = None if action == NONE else action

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
        prefer: Turn | None = None,
    ) -> str | None:
        """The command's name (``"TURN-LEFT"``, ...) or ``None`` for no command.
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
        if action == EITHER:
            return prefer or self.either
        return action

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
    reset_first: bool = True


_OPPOSITE = {"TURN-LEFT": "TURN-RIGHT", "TURN-RIGHT": "TURN-LEFT"}
_FRONT_BUMPERS = frozenset({0, 1, 6, 7})
_REAR_BUMPERS = frozenset({2, 3, 4, 5})
_RIGHT_BUMPERS = frozenset({4, 5, 6, 7})


class CollisionAvoidance:
    """The collision-avoidance client (a commanding sensor): ``react(frame)``."""

    def __init__(
        self,
        table: DecisionTable | None = None,
        sensors: ReactionSensors | ReactionConfig | None = None,
        config: AvoidanceConfig | None = None,
        name: str = NAME,
        priority: int = PRIORITY,
    ) -> None:
        self.table = table or DecisionTable.paper()
        self.sensors = sensors if isinstance(sensors, ReactionSensors) else ReactionSensors(sensors)
        self.config = config or AvoidanceConfig()
        self.name = name
        self.priority = priority
        self._last_turn: Turn | None = None
        self._started = not self.config.reset_first
        self.distances: Distances | None = None
        """the last frame's four distances (for printing and tests)"""
        self.fired = 0
        self._shift: tuple[str, str, float] | None = None
        self._rotated_at = -1.0
        self._contact: str | None = None  # the turn away from the last bumper contact
        self._centred_at = -math.inf

    def prefer(self, distances: Distances) -> Turn:
        """The TURN-L/R rule (see the module's docstring)."""
        left, right = distances.left.range, distances.right.range
        if abs(left - right) >= self.config.either_margin:  # inf - inf is nan: keep
            self._last_turn = "TURN-LEFT" if left > right else "TURN-RIGHT"
        return self._last_turn or self.table.either

    def react(self, frame: Frame) -> Command | None:
        if not self._started:
            self._started = True
            return Command.reset()
        try:
            self.distances = distances = self.sensors.read(frame)
        except SensorFailed:
            self.distances = None
            return Command.stop()  # blind: stand still
        motion = frame.motion
        bumpers = frame.bumpers
        if bumpers is not None and motion is Motion.STOPPED and any(bumpers.pressed):
            return self._recover(bumpers.pressed)
        if self._contact is not None and bumpers is not None and not any(bumpers.pressed):
            # Backed off a contact: turn away from the side that touched, so that
            # the way back to the goal does not run into the same corner again.
            away, self._contact = self._contact, None
            if motion is Motion.BACKWARD:
                return self._turn(away, self.config.turn_angle)
        if motion is not Motion.FORWARD and motion is not Motion.BACKWARD:
            if motion is Motion.ROTATING:
                self._rotated_at = frame.time
            return None
        left, right, frwd, bkwd = distances.labels
        forward = motion is Motion.FORWARD
        blocked = (frwd if forward else bkwd) == "c"
        scan = frame.sonar
        if not blocked and (scan is None or scan.times[0] <= self._rotated_at):
            return None  # fired (partly) while turning: the sides are not to be trusted yet
        if self._shift is not None:
            side, back, since = self._shift
            trigger, other = (left, right) if side == "left" else (right, left)
            if not blocked:
                if trigger == "c" and other == "f" and frame.time - since < self.config.max_shift:
                    return None  # the shift is under way
                self._shift = None
                # Cleared: keep a little of the turn.  Anything else (both sides
                # close: a narrow passage begins; or too long): undo it all.
                part = self.config.return_fraction if trigger == "f" and other == "f" else 1.0
                return self._turn(back, self.config.shift_angle * part)
            self._shift = None  # an obstacle ahead: the table takes over
        if forward and left == right == "c" and not blocked and self._shift is None:
            centring = self._centre(distances, frame.time)
            if centring is not None:
                return centring
        prefer = self.prefer(distances) if left == right else None
        name = self.table.decide(left, right, frwd, bkwd, motion.value, prefer)
        if name is None:
            return None
        self.fired += 1
        if not blocked and left != right and name in _OPPOSITE:
            self._shift = ("left" if left == "c" else "right", _OPPOSITE[name], frame.time)
            return self._turn(name, self.config.shift_angle)
        return self._command(name)

    def _centre(self, distances: Distances, now: float) -> Command | None:
        """In a narrow passage Table 1 has nothing to say (both sides close): keep
        to the middle by a small turn away from the nearer side, now and then."""
        cfg = self.config
        left, right = distances.left.range, distances.right.range
        if not (math.isfinite(left) and math.isfinite(right)):
            return None
        if abs(left - right) < cfg.centre_margin or now - self._centred_at < cfg.centre_period:
            return None
        self._centred_at = now
        return self._turn("TURN-LEFT" if left > right else "TURN-RIGHT", cfg.centre_angle)

    def _turn(self, name: str, angle: float) -> Command:
        if name == "TURN-LEFT":
            self._last_turn = "TURN-LEFT"
            return Command.turn_left(angle)
        self._last_turn = "TURN-RIGHT"
        return Command.turn_right(angle)

    def _command(self, name: str) -> Command:
        cfg = self.config
        if name in _OPPOSITE:
            return self._turn(name, cfg.turn_angle)
        if name == "GO-FRWD":
            return Command.go_forward(cfg.speed)
        if name == "GO-BKWD":
            return Command.go_backward(cfg.speed)
        return Command.stop()

    def _recover(self, pressed: tuple[bool, ...]) -> Command:
        touching = {i for i, p in enumerate(pressed) if p}
        front, rear = bool(touching & _FRONT_BUMPERS), bool(touching & _REAR_BUMPERS)
        speed = self.config.recovery_speed
        right = bool(touching & _RIGHT_BUMPERS)
        self._contact = "TURN-LEFT" if right else "TURN-RIGHT"
        if front and not rear:
            return Command.go_backward(speed)
        if rear and not front:
            return Command.go_forward(speed)
        return Command.stop()
