"""What the simulator records: the truth beside what the robot believes.

Every record is a frozen pydantic model with a ``kind`` literal and a ``time``
(the event loop's clock).  The sensor readings are recorded as the very
:mod:`~commanding_sensors.robot` models the clients received.  They are all
members of the one record union, :data:`commanding_sensors.tooling.trace.TraceRecord`,
and are written and read as JSON lines by the trace's one reader and writer
(:func:`~commanding_sensors.tooling.trace.to_jsonl`,
:func:`~commanding_sensors.tooling.trace.parse_jsonl`).
"""

from __future__ import annotations

from collections import deque
from typing import Literal

from pydantic import BaseModel, ConfigDict

from ..commands import Command
from ..robot import BumperState, InfraredScan, Motion, Pose, RobotState, SonarScan

_RECORD = ConfigDict(frozen=True, ser_json_inf_nan="constants")


class PoseRecord(BaseModel):
    """The true pose and the odometry, sampled every ``telemetry_period``."""

    model_config = _RECORD
    kind: Literal["pose"] = "pose"
    time: float
    true_pose: Pose
    odometry: Pose
    linear: float
    angular: float
    motion: Motion


class CommandRecord(BaseModel):
    """A command the simulated robot executed (``via="stop"``: :meth:`stop` was called)."""

    model_config = _RECORD
    kind: Literal["command"] = "command"
    time: float
    command: Command
    via: Literal["execute", "stop"] = "execute"


class CollisionRecord(BaseModel):
    """The body touched a wall: it stopped here, with these bumpers pressed."""

    model_config = _RECORD
    kind: Literal["collision"] = "collision"
    time: float
    true_pose: Pose
    odometry: Pose
    walls: tuple[str, ...]
    pressed: tuple[bool, ...]


class PlacedRecord(BaseModel):
    """The robot was put somewhere by :meth:`SimulatedRobot.place`."""

    model_config = _RECORD
    kind: Literal["placed"] = "placed"
    time: float
    true_pose: Pose


Record = (
    PoseRecord
    | CommandRecord
    | CollisionRecord
    | PlacedRecord
    | RobotState
    | SonarScan
    | InfraredScan
    | BumperState
)
"""What a simulated robot records (a type for the checker; parsing is the trace's)."""


class Telemetry:
    """The records of one simulated robot, in the order they happened.

    ``limit`` bounds what it keeps (the newest ``limit`` records; ``dropped`` counts
    the rest): a long-lived robot, such as the one behind the serial emulator, runs
    in bounded memory.  ``None`` keeps everything, for a run that is drawn or traced
    at its end.
    """

    def __init__(self, limit: int | None = None) -> None:
        if limit is not None and limit < 0:
            raise ValueError(f"limit: must be at least 0, got {limit!r}")
        self.limit = limit
        self.records: deque[Record] = deque(maxlen=limit)
        self.dropped = 0

    def append(self, record: Record) -> None:
        if self.limit is not None and len(self.records) == self.limit:
            self.dropped += 1
            if self.limit == 0:
                return
        self.records.append(record)

    def skip(self, count: int) -> None:
        """Count ``count`` records as made and dropped at once (a bounded telemetry
        would have dropped them before anyone could read them)."""
        self.dropped += count

    def of_kind(self, kind: str) -> list[Record]:
        return [r for r in self.records if r.kind == kind]
