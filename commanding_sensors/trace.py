"""Run traces: JSON lines of pydantic records, a header first.

A trace holds everything needed to redraw a run's figure and to replay it through
the same clients: the header (trace version, experiment, seed, robot, world,
clients, configuration), every reading the clients were given (sonar scans, state,
infrared, bumpers), every verdict, decision and notice of the server, and, on the
simulator, the true pose, the odometry and every collision.

Every line is one record with a ``kind`` field; :func:`read_trace` turns a line that
is not a valid record into a :class:`TraceError` naming its line number, and keeps
the records before it (``error.trace``).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from .commands import Command, Verdict
from .robot import BumperState, InfraredScan, Robot, RobotState, SonarScan
from .server import Decision, Notice
from .sim.telemetry import CollisionRecord, CommandRecord, PlacedRecord, PoseRecord
from .sim.world import WorldFile

__all__ = [
    "TRACE_VERSION",
    "ClientEntry",
    "Trace",
    "TraceError",
    "TraceHeader",
    "TraceRecord",
    "TracingRobot",
    "read_trace",
    "write_trace",
]

TRACE_VERSION = 1


class ClientEntry(BaseModel):
    """One client of the run, as the roster prints it."""

    model_config = ConfigDict(frozen=True)

    name: str
    id: int
    priority: int


class TraceHeader(BaseModel):
    """The first line of every trace."""

    model_config = ConfigDict(frozen=True, ser_json_inf_nan="constants")

    kind: Literal["header"] = "header"
    version: int = TRACE_VERSION
    experiment: str
    seed: int
    robot: str
    world: WorldFile | None = None
    clients: tuple[ClientEntry, ...] = ()
    config: dict[str, Any] = Field(default_factory=dict)


TraceRecord = Annotated[
    TraceHeader
    | Verdict
    | Decision
    | Notice
    | PoseRecord
    | CollisionRecord
    | PlacedRecord
    | CommandRecord
    | RobotState
    | SonarScan
    | InfraredScan
    | BumperState,
    Field(discriminator="kind"),
]
_RECORD: TypeAdapter[TraceRecord] = TypeAdapter(TraceRecord)


class Trace:
    """A loaded trace: its header and its records in time order."""

    def __init__(self, header: TraceHeader, records: Sequence[BaseModel]) -> None:
        self.header = header
        self.records = list(records)

    def of_kind(self, kind: str) -> list[Any]:
        return [r for r in self.records if getattr(r, "kind", None) == kind]

    @property
    def verdicts(self) -> list[Verdict]:
        return self.of_kind("verdict")

    @property
    def decisions(self) -> list[Decision]:
        return self.of_kind("decision")

    def executed(self) -> list[tuple[str, Command]]:
        """``(client, command)`` of every accepted verdict, in order."""
        return [(v.client, v.command) for v in self.verdicts if v.outcome == "accepted"]


class TraceError(ValueError):
    """A trace line is not a valid record.  ``line`` is its number (from 1);
    ``trace`` holds the records of the lines before it."""

    def __init__(self, path: str, line: int, why: str, trace: Trace | None) -> None:
        super().__init__(f"{path}, line {line}: {why}")
        self.path = path
        self.line = line
        self.trace = trace


def write_trace(path: str | Path, header: TraceHeader, records: Iterable[BaseModel]) -> Path:
    """Write ``header`` then ``records`` as JSON lines; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", encoding="utf-8") as out:
        out.write(header.model_dump_json() + "\n")
        for record in records:
            out.write(record.model_dump_json() + "\n")
    return path


def _why(error: ValidationError | ValueError) -> str:
    if isinstance(error, ValidationError):
        first = error.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "record"
        return f"not a valid record: {where}: {first['msg']}"
    return f"not valid JSON: {error}"


def read_trace(path: str | Path) -> Trace:
    """Load a trace.  Raises :class:`TraceError` at the first bad line (with the
    records before it kept in ``error.trace``)."""
    path = Path(path)
    header: TraceHeader | None = None
    records: list[BaseModel] = []
    with path.open(encoding="utf-8") as lines:
        for number, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                json.loads(line)  # a clearer message for a cut line than pydantic's
                record = _RECORD.validate_json(line)
            except (ValidationError, ValueError) as error:
                partial = Trace(header, records) if header is not None else None
                raise TraceError(str(path), number, _why(error), partial) from None
            if isinstance(record, TraceHeader):
                if header is not None:
                    raise TraceError(str(path), number, "a second header", Trace(header, records))
                if record.version > TRACE_VERSION:
                    raise TraceError(
                        str(path),
                        number,
                        f"trace version {record.version} is newer than {TRACE_VERSION}",
                        None,
                    )
                header = record
            elif header is None:
                raise TraceError(str(path), number, "the first record is not a header", None)
            else:
                records.append(record)
    if header is None:
        raise TraceError(str(path), 1, "empty trace: no header", None)
    return Trace(header, records)


class TracingRobot:
    """Wraps any :class:`~commanding_sensors.robot.Robot` and keeps every reading it
    returns (``readings``), so a run on any robot, simulated or serial, can be traced
    and replayed.  Everything else passes straight through."""

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.readings: list[RobotState | SonarScan | InfraredScan | BumperState] = []

    async def execute(self, command: Command) -> None:
        await self.robot.execute(command)

    async def stop(self) -> None:
        await self.robot.stop()

    async def read_state(self) -> RobotState:
        state = await self.robot.read_state()
        self.readings.append(state)
        return state

    async def read_sonars(self) -> SonarScan:
        scan = await self.robot.read_sonars()
        self.readings.append(scan)
        return scan

    async def read_infrared(self) -> InfraredScan:
        scan = await self.robot.read_infrared()
        self.readings.append(scan)
        return scan

    async def read_bumpers(self) -> BumperState:
        bumpers = await self.robot.read_bumpers()
        self.readings.append(bumpers)
        return bumpers
