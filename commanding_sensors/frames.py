"""What the sensing task publishes and what reacts to it: :class:`Frame`, one
reading of every sensor, and :class:`Reactor`, the shape of a client the hub runs.

A low module beside :mod:`commanding_sensors.robot`: the sensor models
(:mod:`commanding_sensors.sensors`) and the paper's clients
(:mod:`commanding_sensors.clients`) import these and the robot's readings, never
the server or the sensing task.
"""

from __future__ import annotations

from typing import Protocol

from .commands import Command
from .robot import BumperState, InfraredScan, Motion, RobotState, SonarScan

__all__ = ["Frame", "Reactor"]


class Frame:
    """One reading of every sensor, as the sensing task published it.

    ``seq`` counts frames from 1; ``time`` is when the frame was made.  A reading
    that failed is ``None`` and ``errors`` says why (``{"sonar": "..."}``).
    Plain slots, not pydantic: this is the hot path.
    """

    __slots__ = ("bumpers", "errors", "infrared", "seq", "sonar", "state", "time")

    def __init__(
        self,
        seq: int,
        time: float,
        sonar: SonarScan | None,
        infrared: InfraredScan | None,
        bumpers: BumperState | None,
        state: RobotState | None,
        errors: dict[str, str] | None = None,
    ) -> None:
        self.seq = seq
        self.time = time
        self.sonar = sonar
        self.infrared = infrared
        self.bumpers = bumpers
        self.state = state
        self.errors = errors or {}

    @property
    def motion(self) -> Motion | None:
        return self.state.motion if self.state is not None else None

    def __repr__(self) -> str:
        return f"Frame(seq={self.seq}, time={self.time:.3f}, motion={self.motion})"


class Reactor(Protocol):
    """What :meth:`SensorHub.attach` runs as a client: a name, a priority, and one
    reaction per frame (``None``: no command this time)."""

    @property
    def name(self) -> str: ...

    @property
    def priority(self) -> int: ...

    def react(self, frame: Frame) -> Command | None: ...
