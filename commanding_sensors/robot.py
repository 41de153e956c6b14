"""The low-level controller: the one interface both the simulator and the serial
driver implement, and the readings it returns.

The server only ever talks to a :class:`Robot`.  Switching between the simulated
LABMATE and a real one over a serial cable is choosing which object to pass.

Units everywhere: metres, seconds, radians (headings, angular speeds) except where a
command says degrees (the turn angle).  Times are the event loop's clock
(``asyncio.get_running_loop().time()``), so they are virtual seconds in fast mode.
A range of ``math.inf`` means *no echo*.
"""

from __future__ import annotations

import math
from collections.abc import Awaitable, Callable
from enum import StrEnum
from typing import Literal, NamedTuple, Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict, Field

from .commands import Command, CommandName
from .errors import CommandingSensorsError

SONAR_COUNT = 24
SONAR_SPACING_DEG = 15.0
SONAR_FIRST_DEG = 7.5
INFRARED_COUNT = 8


def sonar_angles(count: int = SONAR_COUNT) -> tuple[float, ...]:
    """Sonar bearings in radians, robot frame, counter-clockwise from straight ahead:
    sonar 0 at +7.5 degrees, then every 15 degrees."""
    return tuple(math.radians(SONAR_FIRST_DEG + SONAR_SPACING_DEG * i) for i in range(count))


class Motion(StrEnum):
    """What the robot is doing, as reaction control needs to know it."""

    FORWARD = "forward"
    BACKWARD = "backward"
    ROTATING = "rotating"
    STOPPED = "stopped"


class Pose(NamedTuple):
    """``(x, y, heading)``: metres, metres, radians counter-clockwise from +x."""

    x: float
    y: float
    heading: float


_READING = ConfigDict(frozen=True, ser_json_inf_nan="constants")


class RobotState(BaseModel):
    """The robot as its low-level controller reports it: odometry, not truth."""

    model_config = _READING

    kind: Literal["state"] = "state"
    time: float
    pose: Pose
    linear: float
    angular: float
    motion: Motion


class SonarScan(BaseModel):
    """One firing of the sonar ring.

    ``ranges[i]`` is sonar ``i``'s nearest echo in metres (``inf``: no echo), sonar
    0 at +7.5 degrees and counter-clockwise; ``times[i]`` is when sonar ``i`` fired;
    ``time`` is when the ring finished; ``pose`` is the odometry at that moment.
    """

    model_config = _READING

    kind: Literal["sonar"] = "sonar"
    time: float
    ranges: tuple[float, ...]
    times: tuple[float, ...]
    pose: Pose


class InfraredScan(BaseModel):
    """The infrared proximity sensors: ``ranges[i]`` in metres, ``inf`` when nothing
    is within their short range."""

    model_config = _READING

    kind: Literal["infrared"] = "infrared"
    time: float
    ranges: tuple[float, ...]


class BumperState(BaseModel):
    """The bumpers around the body: ``pressed[i]`` is True while bumper ``i`` touches."""

    model_config = _READING

    kind: Literal["bumpers"] = "bumpers"
    time: float
    pressed: tuple[bool, ...]

    @property
    def any(self) -> bool:
        return any(self.pressed)


class CliffState(BaseModel):
    """The cliff sensors (looking down for a floor): ``seen[i]`` is True while cliff
    sensor ``i`` (its index among the description's cliff sensors) sees a drop-off."""

    model_config = _READING

    kind: Literal["cliffs"] = "cliffs"
    time: float
    seen: tuple[bool, ...]

    @property
    def any(self) -> bool:
        return any(self.seen)


class CommandOutOfLimits(CommandingSensorsError, ValueError):
    """A command asks for what this robot cannot do (too fast, a turn too small or
    too large for it).  Raised by :meth:`RobotLimits.check`, so the server refuses it
    at ``submit``; the message names the field, the value and the limit."""


class RobotLimits(BaseModel):
    """What a robot can do: checked against every command at ``submit``.

    Speeds are the largest the robot takes (m/s for ``speed`` and ``|linear|``,
    rad/s for ``|angular|``).  A turn's ``angle`` (degrees) must lie within
    ``min_turn`` and ``max_turn``; ``min_turn`` is the smallest turn the robot (or
    its wire encoding) can tell from no turn at all.  The defaults are the
    LABMATE's, as the simulator models it.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, strict=True)

    max_speed: float = Field(1.0, gt=0.0)
    max_angular: float = Field(1.5, gt=0.0)
    min_turn: float = Field(0.01, gt=0.0)
    max_turn: float = Field(360.0, gt=0.0)

    def check(self, command: Command) -> None:
        """Raise :class:`CommandOutOfLimits` if this robot cannot carry ``command`` out."""
        name = command.name
        if command.speed is not None and command.speed > self.max_speed:
            _out_of_limits(name, "speed", command.speed, f"at most {self.max_speed:g} m/s")
        if command.linear is not None and abs(command.linear) > self.max_speed:
            _out_of_limits(name, "linear", command.linear, f"within ±{self.max_speed:g} m/s")
        if command.angular is not None and abs(command.angular) > self.max_angular:
            _out_of_limits(name, "angular", command.angular, f"within ±{self.max_angular:g} rad/s")
        if command.angle is not None and not self.min_turn <= command.angle <= self.max_turn:
            _out_of_limits(
                name,
                "angle",
                command.angle,
                f"from {self.min_turn:g} to {self.max_turn:g} degrees",
            )


def _out_of_limits(name: CommandName, field: str, value: float, limit: str) -> None:
    raise CommandOutOfLimits(f"{name} {field} = {value!r}: this robot takes {limit}")


class LinkState(StrEnum):
    """The state of a driver's link to a real robot (any of the drivers)."""

    CONNECTING = "connecting"
    """Opening the port or waiting for the robot's first answer."""
    UP = "up"
    DOWN = "down"
    """The port failed, the robot stopped answering, or it was restarted."""
    CLOSED = "closed"


class RobotError(CommandingSensorsError):
    """The low-level controller could not do what it was asked (link down, refused)."""


@runtime_checkable
class Robot(Protocol):
    """The low-level controller.

    ``execute`` carries out one command and returns once the robot has taken it
    (a turn may still be in progress; :attr:`RobotState.motion` says so).
    ``stop`` must work at any moment, also while an ``execute`` is in flight: it is
    what emergency exits call directly.  Any method may raise :class:`RobotError`.
    ``limits`` says what the robot can do; the server refuses at ``submit`` any
    command beyond them.
    """

    @property
    def limits(self) -> RobotLimits: ...

    async def execute(self, command: Command) -> None: ...

    async def stop(self) -> None: ...

    async def read_state(self) -> RobotState: ...

    async def read_sonars(self) -> SonarScan: ...

    async def read_infrared(self) -> InfraredScan: ...

    async def read_bumpers(self) -> BumperState: ...


@runtime_checkable
class CliffSensing(Protocol):
    """What a robot with cliff sensors adds to :class:`Robot` (optional: a robot
    without them, the LABMATE, the Pioneer, a test double, need not have it).
    ``cliff_count`` is how many it has (0: none, ``read_cliffs`` is never called);
    ``read_cliffs`` may raise :class:`RobotError` like any reading."""

    @property
    def cliff_count(self) -> int: ...

    async def read_cliffs(self) -> CliffState: ...


def cliff_reader(robot: object) -> Callable[[], Awaitable[CliffState]] | None:
    """``robot.read_cliffs`` if ``robot`` has cliff sensors, else ``None`` (what the
    sensing task asks once, so a robot without them costs it nothing)."""
    if isinstance(robot, CliffSensing) and robot.cliff_count > 0:
        return robot.read_cliffs
    return None
