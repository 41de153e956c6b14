"""Run traces: JSON lines of pydantic records, a header first.

A trace holds everything needed to redraw a run's figure and to replay it through
the same clients: the header (trace version, experiment, seed, robot, world,
clients, configuration), every reading the clients were given (sonar scans, state,
infrared; the bumpers only when they change), every verdict, decision and notice of
the server, on the simulator the true pose, the odometry and every collision, and
last an end record (:class:`TraceEnd`: when and why the run ended).

Every line is one record with a ``kind`` field; :func:`read_trace` turns a line that
is not a valid record into a :class:`TraceError` naming its line number, and keeps
the records before it (``error.trace``).  A trace cut cleanly between two lines
loads without an error but has no end record: :attr:`Trace.complete` says so.

A run writes its trace as it goes, through a :class:`TraceWriter` (open with a
header, ``write(record)``, ``flush()``, ``close(end)``) that :func:`open_trace`
picks by the file's suffix from :data:`TRACE_FORMATS` (``.jsonl``: JSON lines, the
canonical format; ``.mcap``: MCAP, :mod:`.mcap_trace`, with the ``foxglove`` extra);
:func:`load_trace` reads either by its suffix.  Every writer (and the live view)
is a :class:`HoldingWriter`: it holds the records written and encodes them
together, at its flushes and when a batch is full: a third to a half of what
encoding each as it comes costs.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, Annotated, Any, Literal, Protocol, Self

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from ..commands import Command, Verdict
from ..errors import CommandingSensorsError, where
from ..robot import BumperState, InfraredScan, Robot, RobotLimits, RobotState, SonarScan
from ..server import Decision, Notice
from ..sim.telemetry import CollisionRecord, CommandRecord, PlacedRecord, PoseRecord
from ..sim.world import WorldFile

__all__ = [
    "TRACE_FORMATS",
    "TRACE_VERSION",
    "ClientEntry",
    "HoldingWriter",
    "JsonLinesWriter",
    "RecordSink",
    "Trace",
    "TraceEnd",
    "TraceError",
    "TraceHeader",
    "TraceRecord",
    "TraceWriter",
    "TracingRobot",
    "foxglove_missing",
    "load_trace",
    "missing_extra",
    "open_trace",
    "parse_jsonl",
    "parse_record",
    "read_trace",
    "to_jsonl",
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
    version: Annotated[int, Field(strict=True)] = TRACE_VERSION
    experiment: str
    seed: int
    robot: str
    world: WorldFile | None = None
    clients: tuple[ClientEntry, ...] = ()
    config: dict[str, Any] = Field(default_factory=dict)


class TraceEnd(BaseModel):
    """The last line of a trace written whole: when the run ended (loop time) and
    why (``"finished"``: the experiment's goal was met; ``"duration"``: its time
    was up; ``"interrupted"``: stopped by the user (Ctrl-C, SIGTERM); ``"error"``:
    stopped by an error)."""

    model_config = ConfigDict(frozen=True)

    kind: Literal["end"] = "end"
    time: float
    reason: str = Field(min_length=1)


AnyRecord = (
    TraceHeader
    | TraceEnd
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
    | BumperState
)
"""Every kind of record a trace holds (each has a ``kind`` literal)."""

TraceRecord = Annotated[AnyRecord, Field(discriminator="kind")]
_RECORD: TypeAdapter[TraceRecord] = TypeAdapter(TraceRecord)


class Trace:
    """A loaded trace: its header, its records in time order and its end record
    (``None`` if the trace has none: the run was cut short, or the file was)."""

    def __init__(
        self, header: TraceHeader, records: Sequence[AnyRecord], end: TraceEnd | None = None
    ) -> None:
        self.header = header
        self.records = list(records)
        self.end = end

    @property
    def complete(self) -> bool:
        """True iff the trace's end record was read (or given)."""
        return self.end is not None

    def of_kind(self, kind: str) -> list[Any]:
        return [r for r in self.records if r.kind == kind]

    @property
    def verdicts(self) -> list[Verdict]:
        return self.of_kind("verdict")

    @property
    def decisions(self) -> list[Decision]:
        return self.of_kind("decision")

    def executed(self) -> list[tuple[str, Command]]:
        """``(client, command)`` of every accepted verdict, in order."""
        return [(v.client, v.command) for v in self.verdicts if v.outcome == "accepted"]


class TraceError(CommandingSensorsError, ValueError):
    """A trace line is not a valid record.  ``line`` is its number (from 1);
    ``trace`` holds the records of the lines before it."""

    def __init__(self, path: str, line: int, why: str, trace: Trace | None) -> None:
        super().__init__(f"{path}, line {line}: {why}" if line else f"{path}: {why}")
        self.path = path
        self.line = line
        self.trace = trace


def to_jsonl(records: Iterable[BaseModel]) -> str:
    """Records as JSON lines, one a line: the one writer of every trace line."""
    return "".join(record.model_dump_json() + "\n" for record in records)


def parse_record(line: str | bytes) -> TraceRecord:
    """One JSON line back as its record (any :data:`TraceRecord`): the one reader of
    every trace line; raises pydantic's ``ValidationError``."""
    return _RECORD.validate_json(line)


def parse_jsonl(lines: str | Iterable[str]) -> list[TraceRecord]:
    """Records back from JSON lines (as :func:`to_jsonl` wrote them), blank lines
    skipped; the first bad line raises pydantic's ``ValidationError``."""
    if isinstance(lines, str):
        lines = lines.splitlines()
    return [parse_record(line) for line in lines if line.strip()]


class RecordSink(Protocol):
    """Anything a run's records stream into as it runs (a trace file, a live
    view): made with the header, which it takes first; then ``write`` each record
    (in time order), ``flush`` at least once a second of robot time, and ``close``
    once, with the end record if the run got that far."""

    def write(self, record: BaseModel) -> None: ...

    def flush(self) -> None: ...

    def close(self, end: TraceEnd | None = None) -> None: ...


class TraceWriter(RecordSink, Protocol):
    """Where a run's records go while it runs.  Made by a format's opener (see
    :data:`TRACE_FORMATS`) with the path and the header, which it writes first;
    then ``write`` each record (in time order), ``flush`` to hand what was written
    to the operating system (a run calls it at least once a second of robot time,
    so a crash or a kill keeps what was collected), and ``close`` once, with the
    end record if the run got that far."""

    path: Path


SYNC_EVERY = 1.0
"""s of wall time: how often a flush also asks the disk to keep the data (fsync),
so a power cut loses at most this much."""

HAND_EVERY = 0.2
"""s of wall time: how often at most a JSON-lines flush hands the held lines to
the operating system (a real-time run flushes every quarter of a second, so each
of its flushes does; a virtual-time run, some hundred robot seconds a wall
second, would otherwise make a system call every few milliseconds)."""

BATCH_RECORDS = 1024
"""The most records a trace writer holds before it encodes them (a few hundred
kilobytes of records: bounded memory)."""


class HoldingWriter:
    """What the trace writers share: ``write`` only holds the record; the held
    records are encoded together (:meth:`_encode`, in the order written) when
    ``batch`` are held, at a flush that hands them on (:meth:`_hand_over`, at
    most once every ``hand_every`` s of wall time) and at the close.

    Encoding a record as it comes, between a simulator step and a client's
    reaction, costs two to three times what it costs among others (the
    interpreter's and the processor's caches are cold each time), and a held
    record is no more at risk than a written one that was not yet handed on: a
    kill loses both.  A subclass opens its file, calls ``super().__init__``,
    then writes the header; it defines :meth:`_encode`, :meth:`_hand_over` and
    :meth:`_finish`.  ``closed``: what a write after the close raises (a
    ``ValueError`` with that message), or ``None``: such a record is dropped."""

    def __init__(
        self, *, hand_every: float, closed: str | None, batch: int = BATCH_RECORDS
    ) -> None:
        self._held: list[BaseModel] = []
        self._batch = max(1, batch)
        self._hand_every = hand_every
        self._handed = time.monotonic()
        self._closed = False
        self._closed_error = closed

    def write(self, record: BaseModel) -> None:
        if self._closed:
            if self._closed_error is not None:
                raise ValueError(self._closed_error)
            return
        self._held.append(record)
        if len(self._held) >= self._batch:
            self._encode_held()

    def _encode_held(self) -> None:
        held, self._held = self._held, []
        if held:
            self._encode(held)

    def flush(self) -> None:
        """Encode what is held and hand it on, at most once every ``hand_every`` s
        of wall time (the run asks every quarter of a second of robot time)."""
        if not self._closed and time.monotonic() - self._handed >= self._hand_every:
            self._encode_held()
            self._hand_over()
            self._handed = time.monotonic()

    def close(self, end: TraceEnd | None = None) -> None:
        """Encode what is held and ``end`` (if the run got that far), then end the
        file (:meth:`_finish`), even if encoding failed."""
        if self._closed:
            return
        try:
            self._encode_held()
            if end is not None:
                self._encode([end])
        finally:
            self._closed = True
            self._held = []
            self._finish()

    def _encode(self, records: Sequence[BaseModel]) -> None:
        """Encode ``records`` (in time order) into the file's buffers."""
        raise NotImplementedError

    def _hand_over(self) -> None:
        """Hand what was encoded to the operating system (or end a chunk)."""
        raise NotImplementedError

    def _finish(self) -> None:
        """Hand over the rest and close the file."""
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()


class JsonLinesWriter(HoldingWriter):
    """The JSON-lines :class:`TraceWriter`: one record a line, the header first."""

    def __init__(self, path: Path, header: TraceHeader, *, hand_every: float = HAND_EVERY) -> None:
        self.path = path
        self._file: IO[bytes] = path.open("wb")
        super().__init__(hand_every=hand_every, closed=f"{path}: the trace is closed")
        self._synced = time.monotonic()
        self._encode([header])
        self._file.flush()

    def _encode(self, records: Sequence[BaseModel]) -> None:
        self._file.write(b"".join(r.__pydantic_serializer__.to_json(r) + b"\n" for r in records))

    def _hand_over(self) -> None:
        self._file.flush()
        if time.monotonic() - self._synced >= SYNC_EVERY:
            os.fsync(self._file.fileno())
            self._synced = time.monotonic()

    def _finish(self) -> None:
        try:
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()


FOXGLOVE_EXTRA = 'pip install -e ".[foxglove]"'
"""How to install what MCAP traces and the live Foxglove view need."""


def foxglove_missing() -> str | None:
    """What MCAP traces and the live Foxglove view lack here, or ``None``: "needs
    the foxglove extra (... missing): pip install ..." to follow what needs it."""
    absent = [m for m in ("foxglove", "mcap") if importlib.util.find_spec(m) is None]
    if not absent:
        return None
    return f"needs the foxglove extra ({', '.join(absent)} missing): {FOXGLOVE_EXTRA}"


def missing_extra(path: str | Path) -> str | None:
    """Why a trace at ``path`` cannot be written or read here (its format's extra
    is not installed), or ``None``: checked before a run, so it fails at the door."""
    if Path(path).suffix.lower() != ".mcap":
        return None
    why = foxglove_missing()
    return None if why is None else f"an MCAP trace {why}"


def _open_mcap(path: Path, header: TraceHeader) -> TraceWriter:
    """The MCAP :class:`TraceWriter` (:mod:`.mcap_trace`), imported only when used:
    it needs the ``foxglove`` extra."""
    why = missing_extra(path)
    if why is not None:
        raise TraceError(str(path), 0, why, None)
    from .mcap_trace import McapTraceWriter

    return McapTraceWriter(path, header)


TRACE_FORMATS: dict[str, Callable[[Path, TraceHeader], TraceWriter]] = {
    ".jsonl": JsonLinesWriter,
    ".mcap": _open_mcap,
}
"""The trace formats by file suffix: each opens a :class:`TraceWriter`.  JSON
lines are the canonical format (no extra needed, read by any tool); MCAP holds
the same records, and Foxglove's views beside them."""


def open_trace(path: str | Path, header: TraceHeader) -> TraceWriter:
    """Open a trace at ``path`` in the format its suffix names, the header written;
    an unknown suffix raises :class:`TraceError` naming the known ones."""
    path = Path(path)
    opener = TRACE_FORMATS.get(path.suffix.lower())
    if opener is None:
        known = ", ".join(sorted(TRACE_FORMATS))
        raise TraceError(str(path), 0, f"a trace is written as one of {known}", None)
    return opener(path, header)


def write_trace(
    path: str | Path,
    header: TraceHeader,
    records: Iterable[BaseModel],
    end: TraceEnd | None = None,
) -> Path:
    """Write ``header``, ``records`` and, last, ``end`` in the format of ``path``'s
    suffix; returns the path.  Without ``end`` the trace reads back as incomplete."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = open_trace(path, header)
    try:
        for record in records:
            if isinstance(record, TraceEnd):
                raise ValueError("the end record goes in write_trace's end, not its records")
            writer.write(record)
    except BaseException:
        writer.close()
        raise
    writer.close(end)
    return path


_BINARY = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f]")
"""Characters no JSON line holds (JSON strings escape them): a binary file."""


def _why(error: ValidationError | ValueError) -> str:
    if isinstance(error, ValidationError):
        first = error.errors()[0]
        at = where(tuple(first["loc"])) if first["loc"] else "record"
        return f"not a valid record: {at}: {first['msg']}"
    return f"not valid JSON: {error}"


def load_trace(path: str | Path) -> Trace:
    """Load a trace in the format its suffix names: :func:`read_trace` for JSON
    lines, :func:`~.mcap_trace.read_mcap_trace` for ``.mcap`` (its errors are
    :class:`TraceError` too, the records before the fault in ``error.trace``)."""
    why = missing_extra(path)
    if why is not None:
        raise TraceError(str(path), 0, why, None)
    if Path(path).suffix.lower() == ".mcap":
        from .mcap_trace import read_mcap_trace

        return read_mcap_trace(path)
    return read_trace(path)


def read_trace(path: str | Path) -> Trace:
    """Load a trace.  Raises :class:`TraceError` at the first bad line (with the
    records before it kept in ``error.trace``, or ``None`` if no header was read)."""
    path = Path(path)
    header: TraceHeader | None = None
    records: list[AnyRecord] = []
    end: TraceEnd | None = None

    def bad(number: int, why: str) -> TraceError:
        partial = Trace(header, records, end) if header is not None else None
        return TraceError(str(path), number, why, partial)

    with path.open("rb") as lines:
        for number, raw in enumerate(lines, start=1):
            try:
                line = raw.decode("utf-8")
            except UnicodeDecodeError:
                raise bad(number, "not a text trace (not UTF-8 text)") from None
            if _BINARY.search(line):
                raise bad(number, "not a text trace (control characters)")
            if not line.strip():
                continue
            try:
                json.loads(line)  # a clearer message for a cut line than pydantic's
                record = parse_record(line)
            except (ValidationError, ValueError) as error:
                raise bad(number, _why(error)) from None
            except RecursionError:
                raise bad(number, "not a valid record: nested too deeply") from None
            if isinstance(record, TraceHeader):
                if header is not None:
                    raise bad(number, "a second header")
                if record.version != TRACE_VERSION:
                    which = "newer than" if record.version > TRACE_VERSION else "not"
                    raise bad(
                        number,
                        f"trace version {record.version} is {which} the version this "
                        f"reads ({TRACE_VERSION})",
                    )
                header = record
            elif header is None:
                raise bad(number, "the first record is not a header")
            elif end is not None:
                raise bad(number, "a record after the end record")
            elif isinstance(record, TraceEnd):
                end = record
            else:
                records.append(record)
    if header is None:
        raise TraceError(str(path), 1, "empty trace: no header", None)
    return Trace(header, records, end)


class TracingRobot:
    """Wraps any :class:`~commanding_sensors.robot.Robot` and keeps the readings it
    returns (``readings``), so a run on any robot, simulated or serial, can be traced
    and replayed.  Every state, sonar and infrared reading is kept; the bumpers are a
    state read many times a second (the sensing task's bumper watch), so a bumper
    reading is kept only when it differs from the one before (the first always):
    :class:`~commanding_sensors.tooling.replay.ReplayRobot` answers with the latest.
    Everything else passes straight through."""

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.readings: list[RobotState | SonarScan | InfraredScan | BumperState] = []
        self._bumpers: tuple[bool, ...] | None = None

    @property
    def limits(self) -> RobotLimits:
        return self.robot.limits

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
        if bumpers.pressed != self._bumpers:
            self._bumpers = bumpers.pressed
            self.readings.append(bumpers)
        return bumpers
