"""What the simulator records: the truth beside what the robot believes.

Every record is a frozen pydantic model with a ``kind`` literal and a ``time``
(the event loop's clock), so a run is a list of records that serialises to JSON
lines and parses back (:func:`parse_jsonl`).  The sensor readings are recorded as
the very :mod:`~commanding_sensors.robot` models the clients received.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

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


Record = Annotated[
    PoseRecord
    | CommandRecord
    | CollisionRecord
    | PlacedRecord
    | RobotState
    | SonarScan
    | InfraredScan
    | BumperState,
    Field(discriminator="kind"),
]
_RECORDS: TypeAdapter[Record] = TypeAdapter(Record)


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

    def to_jsonl(self) -> str:
        return "".join(r.model_dump_json() + "\n" for r in self.records)

    def write_jsonl(self, path: str | Path) -> None:
        Path(path).write_text(self.to_jsonl(), encoding="utf-8")


def parse_jsonl(lines: str | Iterable[str]) -> list[Record]:
    """Records back from JSON lines (as :meth:`Telemetry.to_jsonl` wrote them)."""
    if isinstance(lines, str):
        lines = lines.splitlines()
    return [_RECORDS.validate_json(line) for line in lines if line.strip()]
