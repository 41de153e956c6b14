"""The four sonar logical sensors of reaction control: LS-FRWD, LS-BKWD, LS-LEFT
and LS-RIGHT.

Each groups six sonars by default (a quadrant of the 24-sonar ring: sonar 0 is at
+7.5 degrees, counter-clockwise) and reports an abstract distance, ``"c"`` (close)
or ``"f"`` (far), with the range behind it.  Distances are measured from the sonar
ring (0.25 m from the body's centre on the simulated LABMATE).

Programs, in order:

1. ``sonar``: the nearest valid reading of the group.  A reading is invalid when
   it is not a number, negative, finite but outside the transducer's range, or
   *stuck* (exactly the same value ``stuck_scans`` scans running while the robot
   moved).  ``inf`` (no echo) is valid: nothing within range.  The program fails
   when fewer than ``min_valid`` sonars of the group are valid, or when the ring
   did not answer (no scan, or the same scan again).
2. ``infrared``: the nearest of the group's infrared sensors, plus
   ``infrared_offset`` (from the body's edge to the ring); they see only up to
   their short range, which the output's note says.

Close and far have **hysteresis**: a group becomes close when its range drops
below ``close`` and far again only when it rises above ``far``; in between it
keeps its value, so a reading hovering at a threshold does not flip every scan.
The first reading in between counts as close when below the band's middle.

All four together are one :class:`ReactionSensors`, which the collision-avoidance
client reads; as in the paper, the four act as one client towards the server.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Self

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..body import RING_RADIUS
from ..frames import Frame
from ..robot import INFRARED_COUNT, SONAR_COUNT, Pose
from .errors import explain, read_toml
from .logical import InputFailed, LogicalSensor, Program, confidence

__all__ = [
    "Distance",
    "Distances",
    "GroupConfig",
    "ReactionConfig",
    "ReactionSensors",
    "SonarLogicalSensor",
]

"""m from the body's centre to the sonar ring (the simulated LABMATE's)"""
CLOSE = "c"
FAR = "f"


def _sonar_index(i: int) -> int:
    if not 0 <= i < SONAR_COUNT:
        raise ValueError(f"sonar {i} does not exist (the ring has sonars 0..{SONAR_COUNT - 1})")
    return i


def _infrared_index(i: int) -> int:
    if not 0 <= i < INFRARED_COUNT:
        raise ValueError(f"infrared sensor {i} does not exist (there are 0..{INFRARED_COUNT - 1})")
    return i


SonarIndex = Annotated[int, AfterValidator(_sonar_index)]
InfraredIndex = Annotated[int, AfterValidator(_infrared_index)]
Metres = Annotated[float, Field(gt=0)]


class GroupConfig(BaseModel):
    """One logical sensor: its sonars, its infrared alternate, its thresholds (m)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    sonars: Annotated[tuple[SonarIndex, ...], Field(min_length=1)]
    infrared: tuple[InfraredIndex, ...] = ()
    close: Metres
    """below this the group becomes close"""
    far: Metres
    """above this it becomes far again"""
    min_valid: Annotated[int, Field(ge=1)] | None = None
    """valid sonars needed for the sonar program (default: half the group)"""

    @model_validator(mode="after")
    def _check(self) -> Self:
        if self.close >= self.far:
            raise ValueError(
                f"thresholds: close ({self.close:g} m) must be below far ({self.far:g} m)"
            )
        if len(set(self.sonars)) != len(self.sonars):
            raise ValueError(f"sonars: {list(self.sonars)} lists a sonar twice")
        if self.min_valid is not None and self.min_valid > len(self.sonars):
            raise ValueError(
                f"min_valid: {self.min_valid} exceeds the group's {len(self.sonars)} sonars"
            )
        return self

    @property
    def needed(self) -> int:
        return self.min_valid if self.min_valid is not None else (len(self.sonars) + 1) // 2


def _quadrant(first: int) -> tuple[int, ...]:
    return tuple((first + k) % SONAR_COUNT for k in range(6))


class ReactionConfig(BaseModel):
    """The four logical sensors of reaction control (keys as the paper names them)."""

    model_config = ConfigDict(
        frozen=True, extra="forbid", allow_inf_nan=False, populate_by_name=True
    )

    frwd: GroupConfig = Field(
        GroupConfig(sonars=_quadrant(21), infrared=(7, 0, 1), close=0.45, far=0.55),
        alias="LS-FRWD",
    )
    bkwd: GroupConfig = Field(
        GroupConfig(sonars=_quadrant(9), infrared=(3, 4, 5), close=0.45, far=0.55),
        alias="LS-BKWD",
    )
    left: GroupConfig = Field(
        GroupConfig(sonars=_quadrant(3), infrared=(1, 2, 3), close=0.65, far=0.75),
        alias="LS-LEFT",
    )
    right: GroupConfig = Field(
        GroupConfig(sonars=_quadrant(15), infrared=(5, 6, 7), close=0.65, far=0.75),
        alias="LS-RIGHT",
    )
    stuck_scans: Annotated[int, Field(ge=2)] = 5
    stuck_motion: Metres = 0.05
    """m the robot must have moved for an unchanged reading to count as stuck"""
    min_range: Annotated[float, Field(ge=0)] = 0.15
    max_range: Metres = 10.7
    infrared_offset: Annotated[float, Field(ge=0)] = 0.08
    infrared_reach: Metres = 0.8

    @classmethod
    def load(cls, data: dict[str, Any], source: str = "<reaction config>") -> ReactionConfig:
        """Validate ``data``; a bad entry raises :class:`ConfigError` naming it."""
        try:
            return cls.model_validate(data)
        except ValidationError as error:
            raise explain(source, error) from None

    @classmethod
    def from_toml(cls, path: str | Path) -> ReactionConfig:
        return cls.load(read_toml(path), str(path))

    @classmethod
    def for_corridor(cls, width: float, margin: float = 0.1, band: float = 0.05) -> ReactionConfig:
        """The default front and rear, with side thresholds that keep a robot centred
        in a corridor ``width`` m wide: a side is close once the robot is ``margin``
        off the centre line (``close = width / 2 - ring radius - margin``), far
        again ``band`` later."""
        close = width / 2 - RING_RADIUS - margin
        default = cls()
        left = default.left.model_copy(update={"close": close, "far": close + band})
        right = default.right.model_copy(update={"close": close, "far": close + band})
        return cls.load(
            {
                **default.model_dump(by_alias=True),
                "LS-LEFT": left.model_dump(),
                "LS-RIGHT": right.model_dump(),
            },
            f"corridor of {width:g} m",
        )

    def groups(self) -> dict[str, GroupConfig]:
        return {
            "LS-FRWD": self.frwd,
            "LS-BKWD": self.bkwd,
            "LS-LEFT": self.left,
            "LS-RIGHT": self.right,
        }


@dataclass(frozen=True, slots=True)
class Distance:
    """An abstract distance with its tolerance: ``label`` ``"c"`` or ``"f"`` with its
    ``confidence``; the ``range`` (m from the ring) behind it with ``sigma``."""

    label: str
    confidence: float
    range: float
    sigma: float


class _SonarGroup:
    """The ``sonar`` program of one group (it keeps what stuck detection needs)."""

    def __init__(self, group: GroupConfig, config: ReactionConfig) -> None:
        self.indices = group.sonars
        self.needed = group.needed
        self.config = config
        self._last: dict[int, float] = {}
        self._runs: dict[int, tuple[int, Pose]] = {}
        self._scan_time = -math.inf

    def __call__(self, frame: Frame) -> tuple[float, str]:
        scan = frame.sonar
        if scan is None:
            raise InputFailed(f"the sonar ring did not answer ({frame.errors.get('sonar', '')})")
        if scan.time <= self._scan_time:
            raise InputFailed(f"the sonar ring stopped answering (scan of {scan.time:.3f} again)")
        self._scan_time = scan.time
        cfg = self.config
        lo, hi = cfg.min_range * 0.999, cfg.max_range
        best = math.inf
        valid = 0
        bad: list[str] = []
        for i in self.indices:
            r = scan.ranges[i]
            if r != r or r < lo or (r > hi and r != math.inf):
                bad.append(f"sonar {i} out of range ({r})")
            elif self._stuck(i, r, scan.pose):
                bad.append(f"sonar {i} stuck at {r:g}")
            else:
                valid += 1
                if r < best:
                    best = r
        if valid < self.needed:
            raise InputFailed(f"{valid} of {len(self.indices)} sonars valid: {', '.join(bad)}")
        return best, ", ".join(bad)

    def _stuck(self, i: int, r: float, pose: Pose) -> bool:
        if r == math.inf:
            return False
        if self._last.get(i) != r:
            self._last[i] = r
            self._runs[i] = (1, pose)
            return False
        count, since = self._runs[i]
        self._runs[i] = (count + 1, since)
        moved = math.hypot(pose.x - since.x, pose.y - since.y)
        return count + 1 >= self.config.stuck_scans and moved >= self.config.stuck_motion


class _Infrared:
    """The ``infrared`` program: short range, measured from the body's edge."""

    def __init__(self, indices: tuple[int, ...], config: ReactionConfig) -> None:
        self.indices = indices
        self.offset = config.infrared_offset
        self.note = f"infrared: sees only up to {config.infrared_reach + self.offset:g} m"

    def __call__(self, frame: Frame) -> tuple[float, str]:
        scan = frame.infrared
        if scan is None:
            raise InputFailed(
                f"the infrared sensors did not answer ({frame.errors.get('infrared', '')})"
            )
        best = min(scan.ranges[i] for i in self.indices)
        if best != best or best < 0:
            raise InputFailed(f"infrared out of range ({best})")
        return best + self.offset, self.note


class SonarLogicalSensor:
    """One of LS-FRWD, LS-BKWD, LS-LEFT, LS-RIGHT: a logical sensor over a sonar group
    (alternate: infrared) whose output is a :class:`Distance` with hysteresis."""

    def __init__(self, name: str, group: GroupConfig, config: ReactionConfig) -> None:
        self.name = name
        self.group = group
        programs: list[Program[float]] = [
            Program("sonar", tuple(f"sonar {i}" for i in group.sonars), _SonarGroup(group, config))
        ]
        if group.infrared:
            programs.append(
                Program(
                    "infrared",
                    tuple(f"infrared {i}" for i in group.infrared),
                    _Infrared(group.infrared, config),
                )
            )
        self.logical = LogicalSensor(name, programs)
        self.label: str | None = None

    def classify(self, value: float) -> str:
        """Hysteresis: close below ``close``, far above ``far``, else unchanged."""
        g = self.group
        if value < g.close:
            self.label = CLOSE
        elif value > g.far:
            self.label = FAR
        elif self.label is None:
            self.label = CLOSE if value < (g.close + g.far) / 2 else FAR
        return self.label

    def read(self, frame: Frame) -> tuple[Distance, bool, str]:
        """``(distance, fallback, note)`` for this frame; raises
        :class:`~.logical.SensorFailed` when no program can run."""
        out = self.logical.read(frame)
        value = out.value
        label = self.classify(value)
        sigma = 0.01 * value if math.isfinite(value) else 0.0
        if out.program != "sonar":
            sigma = 0.02
        edge = self.group.far if label == CLOSE else self.group.close
        return (
            Distance(label, confidence(value - edge, sigma), value, sigma),
            out.fallback,
            out.note,
        )


@dataclass(frozen=True, slots=True)
class Distances:
    """The four abstract distances of one frame, and what fell back."""

    left: Distance
    right: Distance
    frwd: Distance
    bkwd: Distance
    fallbacks: tuple[str, ...] = ()
    """notes of the sensors that used an alternate program (``"LS-LEFT: ..."``)"""

    @property
    def labels(self) -> tuple[str, str, str, str]:
        """``(d_left, d_right, d_frwd, d_bkwd)``, as Table 1 orders them."""
        return self.left.label, self.right.label, self.frwd.label, self.bkwd.label


class ReactionSensors:
    """LS-FRWD, LS-BKWD, LS-LEFT and LS-RIGHT together (one logical sensor over four)."""

    def __init__(self, config: ReactionConfig | None = None) -> None:
        self.config = config or ReactionConfig()
        c = self.config
        self.frwd = SonarLogicalSensor("LS-FRWD", c.frwd, c)
        self.bkwd = SonarLogicalSensor("LS-BKWD", c.bkwd, c)
        self.left = SonarLogicalSensor("LS-LEFT", c.left, c)
        self.right = SonarLogicalSensor("LS-RIGHT", c.right, c)
        self.sensors = (self.left, self.right, self.frwd, self.bkwd)

    def read(self, frame: Frame) -> Distances:
        values: list[Distance] = []
        fallbacks: list[str] = []
        for sensor in self.sensors:
            distance, fallback, note = sensor.read(frame)
            values.append(distance)
            if fallback:
                fallbacks.append(f"{sensor.name}: {note}")
        left, right, frwd, bkwd = values
        return Distances(left, right, frwd, bkwd, tuple(fallbacks))
