"""The four sonar logical sensors of reaction control: LS-FRWD, LS-BKWD, LS-LEFT
and LS-RIGHT.

Each groups the sonars of a quarter of the bearings around the robot (front, back,
left, right: see :class:`~commanding_sensors.description.Sector`) and reports an
abstract distance, ``"c"`` (close) or ``"f"`` (far), with the range behind it.
Distances are measured from the sonars.  :class:`ReactionConfig`'s defaults are
the LABMATE's (six sonars of its 24-sonar ring a group; the thresholds the paper's
experiments ran with); :meth:`ReactionConfig.for_description` makes the groups of
any described robot, with thresholds that keep the same clearance from its body's
edge as the LABMATE's keep from its own.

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
3. ``neighbours`` (for a robot without infrared there): the nearest valid
   reading of the group's sonars and ``fallback_sonars`` (the sonars next to the
   quarter), of which one valid reading is enough.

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

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    model_validator,
)

from ..description import RobotDescription, Sector, SensorKind, load_description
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

CLOSE = "c"
FAR = "f"
_NEIGHBOUR_DEG = 30.0
"""degrees beyond a quarter's edges within which a sonar is a neighbour of it"""


def _counts(info: ValidationInfo) -> tuple[int, int]:
    """``(sonars, infrared)`` of the robot being configured: the validation
    context's (see :meth:`ReactionConfig.load`), else the LABMATE's."""
    context = info.context if isinstance(info.context, dict) else {}
    return context.get("sonars", SONAR_COUNT), context.get("infrared", INFRARED_COUNT)


def _sonar_index(i: int, info: ValidationInfo) -> int:
    count = _counts(info)[0]
    if not 0 <= i < count:
        which = f"the ring has sonars 0..{count - 1}" if count else "the robot has none"
        raise ValueError(f"sonar {i} does not exist ({which})")
    return i


def _infrared_index(i: int, info: ValidationInfo) -> int:
    count = _counts(info)[1]
    if not 0 <= i < count:
        which = f"there are 0..{count - 1}" if count else "the robot has none"
        raise ValueError(f"infrared sensor {i} does not exist ({which})")
    return i


SonarIndex = Annotated[int, AfterValidator(_sonar_index)]
InfraredIndex = Annotated[int, AfterValidator(_infrared_index)]
Metres = Annotated[float, Field(gt=0)]


class GroupConfig(BaseModel):
    """One logical sensor: its sonars, its infrared alternate, its thresholds (m)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    sonars: tuple[SonarIndex, ...]
    """none: a robot without sonar there (the Create 2): the infrared program, or,
    with no infrared either, a quarter without sensors, read as clear"""
    infrared: tuple[InfraredIndex, ...] = ()
    close: Metres
    """below this the group becomes close"""
    far: Metres
    """above this it becomes far again"""
    min_valid: Annotated[int, Field(ge=1)] | None = None
    """valid sonars needed for the sonar program (default: half the group)"""
    fallback_sonars: tuple[SonarIndex, ...] = ()
    """the sonars next to the group's, for its ``neighbours`` program (none: no such
    program)"""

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


_SECTORS = {"LS-FRWD": Sector.FRONT, "LS-BKWD": Sector.BACK, "LS-LEFT": Sector.LEFT,
            "LS-RIGHT": Sector.RIGHT}  # fmt: skip


def _edge(description: RobotDescription, sector: Sector) -> float:
    """m of body in front of the quarter's nearest-to-the-edge sonar: its reading
    minus this is the clearance from the body's edge (inf: no sonar there)."""
    sonars = description.sector(SensorKind.SONAR, sector)
    return min((description.sonar_to_edge(i) for i in sonars), default=math.inf)


def _side(description: RobotDescription) -> float:
    """m from the centre line to the side sonars (the farthest of LS-LEFT's)."""
    left = description.sector(SensorKind.SONAR, Sector.LEFT)
    return max((description.sonars[i].y for i in left), default=0.0)


def _nearest_ahead(description: RobotDescription, i: int) -> float:
    """Radians between straight ahead and the ray of sonar ``i``'s cone nearest to it."""
    sonar = description.sonars[i]
    return math.radians(max(0.0, abs(math.remainder(sonar.bearing_deg, 360.0)) - sonar.half_cone))


def _reach_ahead(description: RobotDescription, sonars: tuple[int, ...], close: float) -> float:
    """m ahead of the body's front edge where a wall straight ahead makes a group of
    these sonars close at ``close`` (the farthest of its sonars' cones)."""
    front = max(x for x, _ in description.outline())
    reach = [
        description.sonars[i].x + close * math.cos(a) - front
        for i in sonars
        if (a := _nearest_ahead(description, i)) < math.pi / 2
    ]
    return max(reach, default=-math.inf)


def _side_close_ahead(
    description: RobotDescription, sonars: tuple[int, ...], reach: float
) -> float:
    """The largest ``close`` for which a wall straight ahead makes a group of these
    sonars close no farther than ``reach`` ahead of the front edge."""
    front = max(x for x, _ in description.outline())
    limits = [
        (reach + front - description.sonars[i].x) / math.cos(a)
        for i in sonars
        if (a := _nearest_ahead(description, i)) < math.pi / 2
    ]
    return min(limits, default=math.inf)


def _shifts(description: RobotDescription) -> dict[str, float]:
    """How much each of the LABMATE's thresholds moves for ``description`` (m, to
    the micrometre, so that the LABMATE's own are exactly the defaults):

    - LS-FRWD, LS-BKWD: by how much more body the robot has in front of (behind)
      its sonars, so that they mean the same clearance from its edge;
    - LS-LEFT, LS-RIGHT: by how much more body it has beside its side sonars, but
      no more than keeps a wall straight ahead from making a side close sooner
      (nearer the front edge) than on the LABMATE, so that Table 1 sees the way
      ahead close first and turns, as on the LABMATE.
    """
    labmate = load_description("labmate")
    default = ReactionConfig()
    shifts: dict[str, float] = {}
    for name, group in default.groups().items():
        sector = _SECTORS[name]
        shift = _edge(description, sector) - _edge(labmate, sector)
        if sector in (Sector.LEFT, Sector.RIGHT):
            ours = description.sector(SensorKind.SONAR, sector)
            theirs = labmate.sector(SensorKind.SONAR, sector)
            reach = _reach_ahead(labmate, theirs, group.close)
            shift = min(shift, _side_close_ahead(description, ours, reach) - group.close)
        shifts[name] = round(shift, 6) if math.isfinite(shift) else 0.0
    return shifts


def _neighbours(description: RobotDescription, sector: Sector) -> tuple[int, ...]:
    """The sonars outside ``sector`` within :data:`_NEIGHBOUR_DEG` of its edges."""
    inside = set(description.sector(SensorKind.SONAR, sector))
    out = []
    for i, sonar in enumerate(description.sonars):
        offset = (sonar.bearing_deg - sector.start_deg) % 360.0
        if i not in inside and (offset <= 90.0 + _NEIGHBOUR_DEG or offset >= 360 - _NEIGHBOUR_DEG):
            out.append(i)
    return tuple(out)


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
    def load(
        cls,
        data: dict[str, Any],
        source: str = "<reaction config>",
        description: RobotDescription | None = None,
    ) -> ReactionConfig:
        """Validate ``data`` (sensor indices against ``description``'s sensors, by
        default the LABMATE's); a bad entry raises :class:`ConfigError` naming it."""
        context = None
        if description is not None:
            context = {"sonars": len(description.sonars), "infrared": len(description.infrared)}
        try:
            return cls.model_validate(data, context=context)
        except ValidationError as error:
            raise explain(source, error) from None

    @classmethod
    def from_toml(
        cls, path: str | Path, description: RobotDescription | None = None
    ) -> ReactionConfig:
        return cls.load(read_toml(path), str(path), description)

    @classmethod
    def for_description(cls, description: RobotDescription) -> ReactionConfig:
        """The four logical sensors of a described robot: each groups the sonars
        (and infrared sensors) of its quarter; a quarter without infrared falls back
        on its neighbouring sonars.  The thresholds are the defaults moved by the
        robot's body (see :func:`_shifts`); for the LABMATE this is the default
        config itself."""
        default = cls()
        shifts = _shifts(description)
        groups: dict[str, Any] = {}
        for name, group in default.groups().items():
            sector = _SECTORS[name]
            shift = shifts[name]
            infrared = description.sector(SensorKind.INFRARED, sector)
            groups[name] = {
                "sonars": description.sector(SensorKind.SONAR, sector),
                "infrared": infrared,
                # A quarter without sonar keeps the LABMATE's thresholds, beyond a
                # short infrared's reach: whatever it sees there reads close.
                "close": group.close + shift,
                "far": group.far + shift,
                "fallback_sonars": () if infrared else _neighbours(description, sector),
            }
        sonars, irs = description.sonars, description.infrared
        return cls.load(
            {
                **groups,
                "stuck_scans": default.stuck_scans,
                "stuck_motion": default.stuck_motion,
                "min_range": min((s.min_range for s in sonars), default=default.min_range),
                "max_range": max((s.max_range for s in sonars), default=default.max_range),
                "infrared_reach": max((s.max_range for s in irs), default=0.8),
            },
            f"the description of {description.name}",
            description,
        )

    @classmethod
    def for_corridor(
        cls,
        width: float,
        margin: float = 0.1,
        band: float = 0.05,
        description: RobotDescription | None = None,
    ) -> ReactionConfig:
        """The front and rear of :meth:`for_description` (default: the LABMATE's),
        with side thresholds that keep a robot centred in a corridor ``width`` m
        wide: a side is close once the robot is ``margin`` off the centre line
        (``close = width / 2 - side - margin``, ``side`` how far its side sonars are
        from its centre line: 0.25 m, the ring's radius, on the LABMATE), far again
        ``band`` later."""
        labmate = load_description("labmate")
        robot = description or labmate
        side = 0.25 + (_side(robot) - _side(labmate))
        close = width / 2 - side - margin
        default = cls.for_description(robot) if description is not None else cls()
        left = default.left.model_copy(update={"close": close, "far": close + band})
        right = default.right.model_copy(update={"close": close, "far": close + band})
        return cls.load(
            {
                **default.model_dump(by_alias=True),
                "LS-LEFT": left.model_dump(),
                "LS-RIGHT": right.model_dump(),
            },
            f"corridor of {width:g} m",
            robot,
        )

    def check(self, description: RobotDescription) -> None:
        """Raise :class:`ConfigError` if a group names a sensor ``description``
        does not have."""
        self.load(self.model_dump(by_alias=True), f"reaction config for {description.name}",
                  description)  # fmt: skip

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
    """The ``sonar`` program of one group, or (``wide``) its ``neighbours``
    program (it keeps what stuck detection needs)."""

    def __init__(self, group: GroupConfig, config: ReactionConfig, wide: bool = False) -> None:
        self.indices = (*group.sonars, *group.fallback_sonars) if wide else group.sonars
        self.needed = 1 if wide else group.needed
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


def _blind(frame: Frame) -> tuple[float, str]:
    """The program of a quarter without sensors: nothing is known there."""
    return math.inf, "no sensor in this quarter: read as clear"


class SonarLogicalSensor:
    """One of LS-FRWD, LS-BKWD, LS-LEFT, LS-RIGHT: a logical sensor over a sonar group
    (alternate: infrared) whose output is a :class:`Distance` with hysteresis."""

    def __init__(self, name: str, group: GroupConfig, config: ReactionConfig) -> None:
        self.name = name
        self.group = group
        programs: list[Program[float]] = []
        if group.sonars:
            programs.append(
                Program(
                    "sonar", tuple(f"sonar {i}" for i in group.sonars), _SonarGroup(group, config)
                )
            )
        if group.infrared:
            programs.append(
                Program(
                    "infrared",
                    tuple(f"infrared {i}" for i in group.infrared),
                    _Infrared(group.infrared, config),
                )
            )
        if group.fallback_sonars:
            wide = (*group.sonars, *group.fallback_sonars)
            programs.append(
                Program(
                    "neighbours",
                    tuple(f"sonar {i}" for i in wide),
                    _SonarGroup(group, config, wide=True),
                )
            )
        if not programs:  # a quarter without sensors (the Create 2's back)
            programs.append(Program("none", (), _blind))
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
    """LS-FRWD, LS-BKWD, LS-LEFT and LS-RIGHT together (one logical sensor over four),
    for the robot ``description`` describes (default: the LABMATE).  ``config``
    defaults to :meth:`ReactionConfig.for_description`; one given is checked
    against the description's sensors."""

    def __init__(
        self,
        config: ReactionConfig | None = None,
        description: RobotDescription | None = None,
    ) -> None:
        if config is None:
            config = (
                ReactionConfig.for_description(description) if description else ReactionConfig()
            )
        elif description is not None:
            config.check(description)
        self.config = config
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
