"""What the sensing task publishes and what reacts to it: :class:`Frame`, one
reading of every sensor, and :class:`Reactor`, the shape of a client the hub runs,
with its optional lifecycle (:class:`Behaviour`, :class:`Status`).

A low module beside :mod:`commanding_sensors.robot`: the sensor models
(:mod:`commanding_sensors.sensors`) and the paper's clients
(:mod:`commanding_sensors.clients`) import these and the robot's readings, never
the server or the sensing task.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Protocol

from .commands import Command
from .robot import BumperState, CliffState, InfraredScan, Motion, RobotState, SonarScan

__all__ = [
    "Behaviour",
    "Frame",
    "Reactor",
    "Status",
    "notify_attached",
    "notify_detached",
    "status_of",
]


class Frame:
    """One reading of every sensor, as the sensing task published it.

    ``seq`` counts frames from 1; ``time`` is when the frame was made.  A reading
    that failed is ``None`` and ``errors`` says why (``{"sonar": "..."}``).
    ``cliffs`` is ``None`` for a robot without cliff sensors (see
    :class:`~commanding_sensors.robot.CliffSensing`).
    Plain slots, not pydantic: this is the hot path.
    """

    __slots__ = ("bumpers", "cliffs", "errors", "infrared", "seq", "sonar", "state", "time")

    def __init__(
        self,
        seq: int,
        time: float,
        sonar: SonarScan | None,
        infrared: InfraredScan | None,
        bumpers: BumperState | None,
        state: RobotState | None,
        errors: dict[str, str] | None = None,
        cliffs: CliffState | None = None,
    ) -> None:
        self.seq = seq
        self.time = time
        self.sonar = sonar
        self.infrared = infrared
        self.bumpers = bumpers
        self.state = state
        self.errors = errors or {}
        self.cliffs = cliffs

    @property
    def motion(self) -> Motion | None:
        return self.state.motion if self.state is not None else None

    def __repr__(self) -> str:
        return f"Frame(seq={self.seq}, time={self.time:.3f}, motion={self.motion})"


class Status(StrEnum):
    """How a behaviour is doing, in the spirit of py_trees: ``running`` (still at
    it, the state of every reactor that says nothing), ``succeeded`` (it did what
    it is for: the goal reached, a door passed) or ``failed`` (it cannot)."""

    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"


class Reactor(Protocol):
    """What :meth:`SensorHub.attach` runs as a client: a name, a priority, and one
    reaction per frame (``None``: no command this time).

    That is all a client needs.  It may also have a lifecycle, each part optional
    (:class:`Behaviour` gives all three, doing nothing):

    - ``on_attach()``: called by :meth:`SensorHub.attach`, once per attachment,
      before its client connects to the server and before its first frame (start
      afresh here: what a previous attachment left no longer holds);
    - ``on_detach()``: called once when it stops reacting, whatever the reason: a
      supervisor detached it, the hub closed, its client was disconnected or
      crashed.  It is no longer given frames;
    - ``status``: a :class:`Status` (read when someone asks: a supervisor's phase,
      an experiment's end).  The hub does not act on it: a behaviour that
      succeeded is still given frames until it is detached.
    """

    @property
    def name(self) -> str: ...

    @property
    def priority(self) -> int: ...

    def react(self, frame: Frame) -> Command | None: ...


class Behaviour:
    """A base for a reactor with a lifecycle: the hooks of :class:`Reactor`, doing
    nothing, and ``status`` running.  Subclass it and override what you need."""

    status: Status = Status.RUNNING

    def on_attach(self) -> None:
        """Called by :meth:`SensorHub.attach`, before the client connects and
        before the first frame."""

    def on_detach(self) -> None:
        """Called once when the behaviour stops reacting (detached, the hub
        closed, its client disconnected or crashed)."""


def status_of(reactor: object) -> Status:
    """The reactor's :class:`Status`; running if it has none."""
    return Status(getattr(reactor, "status", Status.RUNNING))


def notify_attached(reactor: object) -> None:
    """Call the reactor's ``on_attach`` if it has one."""
    hook = getattr(reactor, "on_attach", None)
    if hook is not None:
        hook()


def notify_detached(reactor: object) -> None:
    """Call the reactor's ``on_detach`` if it has one."""
    hook = getattr(reactor, "on_detach", None)
    if hook is not None:
        hook()
