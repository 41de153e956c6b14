"""Commands and verdicts: what a client asks for, and what the server answers.

A :class:`Command` is one of the paper's LABMATE commands (``RESET``, ``STOP``,
``GO-FRWD``, ``GO-BKWD``, ``TURN-LEFT``, ``TURN-RIGHT``) or ``VELOCITY`` for clients
that steer continuously.  It says *what* to do; who asks and at which priority is
added by the server when a client submits it, and comes back in the :class:`Verdict`.

Both are frozen pydantic models: a bad value fails where it enters, with a message
that names the field and the value.  Types are strict: ``"0.3"`` or ``True`` is
not a speed (a whole number is).  What a particular robot can do (its top speed,
its smallest turn) is checked at ``submit`` against its
:class:`~commanding_sensors.robot.RobotLimits`.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Any, Literal, Self

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidatorFunctionWrapHandler,
    WrapValidator,
    model_validator,
)

PRIORITY_HIGHEST = 1
PRIORITY_LOWEST = 10

Priority = Annotated[int, Field(ge=PRIORITY_HIGHEST, le=PRIORITY_LOWEST, strict=True)]
"""1 is the highest priority, 10 the lowest; 1 is by convention collision avoidance."""

Number = Annotated[float, Field(strict=True)]
"""A real number: a float or an int, never a bool or a string."""


class CommandName(StrEnum):
    """The command vocabulary, spelled as the paper spells it (and as logs print it)."""

    RESET = "RESET"
    STOP = "STOP"
    GO_FRWD = "GO-FRWD"
    GO_BKWD = "GO-BKWD"
    TURN_LEFT = "TURN-LEFT"
    TURN_RIGHT = "TURN-RIGHT"
    VELOCITY = "VELOCITY"


_NEEDS: dict[CommandName, frozenset[str]] = {
    CommandName.RESET: frozenset(),
    CommandName.STOP: frozenset(),
    CommandName.GO_FRWD: frozenset({"speed"}),
    CommandName.GO_BKWD: frozenset({"speed"}),
    CommandName.TURN_LEFT: frozenset({"angle"}),
    CommandName.TURN_RIGHT: frozenset({"angle"}),
    CommandName.VELOCITY: frozenset({"linear", "angular"}),
}
_PARAMETERS = ("speed", "angle", "linear", "angular")

MOTION_COMMANDS = frozenset(
    {
        CommandName.GO_FRWD,
        CommandName.GO_BKWD,
        CommandName.TURN_LEFT,
        CommandName.TURN_RIGHT,
        CommandName.VELOCITY,
    }
)
"""Commands that can set the robot moving (an emergency lock refuses these first)."""


class Command(BaseModel):
    """One command for the low-level controller.

    ``speed`` is in m/s (``GO-FRWD``, ``GO-BKWD``; never negative: the name gives
    the direction), ``angle`` in degrees (``TURN-LEFT``, ``TURN-RIGHT``; positive),
    ``linear`` in m/s and ``angular`` in rad/s (``VELOCITY``, either sign).
    ``ttl`` is an optional time-to-live in seconds: a command still pending when it
    is older than that is answered ``expired`` instead of executed.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    name: CommandName
    speed: Annotated[Number, Field(ge=0.0)] | None = None
    angle: Annotated[Number, Field(gt=0.0, le=360.0)] | None = None
    linear: Number | None = None
    angular: Number | None = None
    ttl: Annotated[Number, Field(gt=0.0)] | None = None

    @model_validator(mode="after")
    def _parameters_match_name(self) -> Self:
        needs = _NEEDS[self.name]
        for field in _PARAMETERS:
            value = getattr(self, field)
            if field in needs and value is None:
                raise ValueError(f"{self.name} needs field {field!r}")
            if field not in needs and value is not None:
                raise ValueError(f"{self.name} takes no field {field!r} (got {value!r})")
        return self

    # Constructors, one per command, so user code reads like the paper.
    @classmethod
    def reset(cls, *, ttl: float | None = None) -> Command:
        """RESET: zero the odometry (the pose becomes (0, 0, 0) where the robot is);
        the motion is not changed.  ``ttl``: seconds after which, not yet decided,
        it expires (every constructor takes one)."""
        return cls(name=CommandName.RESET, ttl=ttl)

    @classmethod
    def stop(cls, *, ttl: float | None = None) -> Command:
        """STOP: brake to a standstill (both speeds 0; a turn under way is dropped)."""
        return cls(name=CommandName.STOP, ttl=ttl)

    @classmethod
    def go_forward(cls, speed: float = 0.3, *, ttl: float | None = None) -> Command:
        """GO-FRWD at ``speed`` m/s (above 0, at most the robot's ``max_linear``)
        until another motion command; the heading is kept (no rotation)."""
        return cls(name=CommandName.GO_FRWD, speed=speed, ttl=ttl)

    @classmethod
    def go_backward(cls, speed: float = 0.3, *, ttl: float | None = None) -> Command:
        """GO-BKWD at ``speed`` m/s (above 0), straight back, until superseded."""
        return cls(name=CommandName.GO_BKWD, speed=speed, ttl=ttl)

    @classmethod
    def turn_left(cls, angle: float = 15.0, *, ttl: float | None = None) -> Command:
        """TURN-LEFT by ``angle`` degrees (counter-clockwise), in place: the robot
        stops translating, rotates, then resumes its previous translation (the
        linear speed of the last GO-* or VELOCITY; a VELOCITY's rotation is not
        resumed).  Between the robot's smallest and largest turn."""
        return cls(name=CommandName.TURN_LEFT, angle=angle, ttl=ttl)

    @classmethod
    def turn_right(cls, angle: float = 15.0, *, ttl: float | None = None) -> Command:
        """TURN-RIGHT by ``angle`` degrees (clockwise); otherwise as :meth:`turn_left`."""
        return cls(name=CommandName.TURN_RIGHT, angle=angle, ttl=ttl)

    @classmethod
    def velocity(cls, linear: float, angular: float, *, ttl: float | None = None) -> Command:
        """VELOCITY: drive at ``linear`` m/s (negative: backwards) and ``angular``
        rad/s (positive: counter-clockwise) until superseded, each within the
        robot's limits; a TURN while it runs keeps only its linear speed."""
        return cls(name=CommandName.VELOCITY, linear=linear, angular=angular, ttl=ttl)

    @property
    def is_motion(self) -> bool:
        return self.name in MOTION_COMMANDS

    def __str__(self) -> str:
        params = [f"{f}={getattr(self, f):g}" for f in _PARAMETERS if getattr(self, f) is not None]
        return f"{self.name}({', '.join(params)})" if params else str(self.name)


def _keep_command(value: Any, handler: ValidatorFunctionWrapHandler) -> Any:
    """A :class:`Command` instance was validated when it was made: keep it as it is
    (pydantic would run its checks again for every verdict); validate anything else."""
    return value if type(value) is Command else handler(value)


CommandField = Annotated[Command, WrapValidator(_keep_command)]
"""A command inside another record (submission, verdict)."""


def _false(value: object) -> bool:
    return value is False


class Outcome(StrEnum):
    """What became of a submitted command.  Every command gets exactly one."""

    ACCEPTED = "accepted"
    """It won its decision and the robot executed it."""
    REJECTED = "rejected"
    """Another command won the same decision; ``Verdict.executed`` names it."""
    EXPIRED = "expired"
    """It was older than its ``ttl`` when the server considered it."""
    REFUSED = "refused"
    """A lock refused it, its client disconnected, or the server is stopping."""
    FAILED = "failed"
    """It won, but the robot raised (or did not answer in time) while executing it."""
    WITHDRAWN = "withdrawn"
    """Its submitter gave up (cancelled the wait) before its decision: never executed."""


class Submission(BaseModel):
    """A command as a client submitted it: its number, who sent it, at which priority."""

    model_config = ConfigDict(frozen=True)

    id: int
    client: str
    client_id: int
    priority: Priority
    command: CommandField


class Verdict(BaseModel):
    """The server's answer to one submitted command.

    ``id``, ``client`` (its name), ``client_id`` (its number, as the paper's logs
    print it), ``priority`` and ``command`` describe the submission;
    ``executed`` is the command that was chosen in its decision (itself, if it was
    accepted; the winner, if it was rejected; ``None`` if nothing was chosen).
    ``decision`` is the number of the decision that answered it (``None`` when it
    was answered outside a decision, e.g. refused by an emergency lock).
    ``clamped``: the command was over its client's limits and brought down to them
    (``command`` is the clamped one); left out of the JSON when false, so records
    of clients without limits read as they always did.
    """

    model_config = ConfigDict(frozen=True)

    kind: Literal["verdict"] = "verdict"
    id: int
    client: str
    client_id: int
    priority: Priority
    command: CommandField
    outcome: Outcome
    executed: Submission | None = None
    decision: int | None = None
    submitted_at: float
    decided_at: float
    reason: str = ""
    clamped: bool = Field(False, exclude_if=_false)

    def log_line(self) -> str:
        """The paper's style: ``Accepted GO-FRWD from 2``."""
        return f"{self.outcome.capitalize()} {self.command.name} from {self.client_id}"
