"""MCAP traces: the run as Foxglove (and every MCAP tool) reads it.

An MCAP trace holds the very records of a JSON-lines trace (:mod:`.trace`), one
message each on a JSON channel named after its kind (``/trace/verdict``,
``/trace/state``, ...) whose JSON schema is the pydantic model's, so nothing is
lost and :func:`read_mcap_trace` gives back the same :class:`~.trace.Trace`.
Beside them it holds the views Foxglove draws with its well-known schemas, all
stamped in robot time (the event loop's clock):

``/world``      SceneUpdate: the walls, the doors, the goal and the start
``/tf``         FrameTransforms: ``world -> robot`` (the true pose, on the
                simulator), ``world -> odom`` (the start, where the odometry
                begins), ``odom -> odometry`` (the odometry the robot reports;
                over a serial link ``odom -> robot`` too)
``/paths``      SceneUpdate: the true path and the odometry path, whole, every 20 s
``/paths/recent`` SceneUpdate: their parts since, every 2 s
``/sonar``      LaserScan: the ring, from the robot frame
``/infrared``   LaserScan: the infrared sensors, from the robot frame
``/bumpers``    SceneUpdate: the bumpers on the body, red while pressed
``/log``        Log: every verdict, decision, notice and collision in the paper's
                words (``Accepted TURN-LEFT from 1``)
``/control``    JSON: who has control (client, its number; 0 and ``idle``: nobody)

:class:`FoxgloveChannels` turns records into these messages on a Foxglove SDK
context; :class:`McapTraceWriter` puts such a context into a file,
:mod:`.foxglove_live` onto a WebSocket.  The JSON channels write "no echo" (an
infinite range) as ``null``, which JSON has and Foxglove reads; the reader turns it
back into infinity.

It needs the ``foxglove`` extra (``pip install -e ".[foxglove]"``: ``mcap``, the
reader, and ``foxglove-sdk``, the writer and the live server), so the runner and
the replay import it only for a ``.mcap`` path.
"""

from __future__ import annotations

import itertools
import json
import math
import operator
import struct
import typing
from collections.abc import Callable, Iterable, Iterator, Sequence
from functools import cache
from pathlib import Path
from typing import Any

import foxglove
import foxglove.channel
import mcap.exceptions
import mcap.records
import mcap.stream_reader
import zstandard
from foxglove import messages as fm
from foxglove.mcap import MCAPWriteOptions
from pydantic import BaseModel, ConfigDict, ValidationError

from ..commands import Outcome, Verdict
from ..description import Sensor, load_description
from ..errors import CommandingSensorsError
from ..robot import BumperState, InfraredScan, Pose, RobotState, SonarScan
from ..server import Decision, Notice
from ..sim.telemetry import CollisionRecord, PoseRecord
from ..sim.world import World
from .trace import (
    BATCH_RECORDS,
    SYNC_EVERY,
    TRACE_VERSION,
    AnyRecord,
    HoldingWriter,
    Trace,
    TraceEnd,
    TraceError,
    TraceHeader,
    _why,
    parse_record,
)

__all__ = [
    "TOPICS",
    "ControlChange",
    "FoxgloveChannels",
    "McapTraceError",
    "McapTraceWriter",
    "SensorGeometry",
    "SensorLayout",
    "read_mcap_trace",
    "record_schema",
    "sensor_geometry",
    "write_mcap_trace",
]

RECORD_PREFIX = "/trace/"
"""The JSON channels of the records themselves: ``/trace/<kind>``."""

TOPICS = (
    "/world",
    "/tf",
    "/paths",
    "/paths/recent",
    "/sonar",
    "/infrared",
    "/bumpers",
    "/log",
    "/control",
)
"""The channels of Foxglove's views, beside the record channels."""

_VIEW_SCHEMAS: dict[str, Any] = {
    "/world": fm.SceneUpdate,
    "/tf": fm.FrameTransforms,
    "/paths": fm.SceneUpdate,
    "/paths/recent": fm.SceneUpdate,
    "/sonar": fm.LaserScan,
    "/infrared": fm.LaserScan,
    "/bumpers": fm.SceneUpdate,
    "/log": fm.Log,
}
"""Each view channel's message type (a well-known Foxglove schema); ``/control``
is a JSON channel."""

PATH_PIECE = 2.0
"""s of robot time between two messages of each path's recent part
(``/paths/recent``), and of the world and the odometry's origin again."""
PATH_WHOLE = 20.0
"""s of robot time between two messages of each whole path (``/paths``); the
recent part starts over from there.  A viewer that jumps in time shows the last
message of each topic: the two together are the path up to then."""
PATH_HEIGHT = 0.01
"""m above the floor the paths are drawn at (over the walls' base lines): the
height of the line's own pose, so that its points, at height 0, are two numbers
each on the wire, not three (a third less of the paths' bytes)."""
PATH_POINTS = 2000
"""The most points a whole path is sent with: past it, every other one is left
out, so that a message stays bounded however long the run."""

CHUNK_SIZE = 256 * 1024
"""bytes (uncompressed) of an MCAP chunk: a run killed mid-way loses at most the
chunk it was filling (about a quarter of a minute of experiment 1's robot time)."""

MCAP_MAGIC = b"\x89MCAP0\r\n"
"""The first bytes of every MCAP file (the MCAP specification's magic)."""

_RECORD_MODELS: dict[str, type[BaseModel]] = {
    model.model_fields["kind"].default: model for model in typing.get_args(AnyRecord)
}
_NO_ECHO_KINDS = frozenset({"sonar", "infrared"})
"""Records whose only non-finite numbers are ranges with no echo."""


class McapTraceError(TraceError):
    """An MCAP trace is cut short or holds a bad record.  ``line`` is the number
    of the record (from 1) where reading stopped (0 when the file itself is cut
    short, not a record); ``trace`` holds the records before it (``None`` if no
    header was read), as :class:`TraceError`'s do."""

    def __init__(self, path: str, record: int, why: str, trace: Trace | None) -> None:
        ValueError.__init__(self, f"{path}, record {record}: {why}" if record else f"{path}: {why}")
        self.path = path
        self.line = record
        self.trace = trace


class ControlChange(BaseModel):
    """Who has control from ``time`` on (``/control``): a client by its name and
    number, or nobody (``idle``, number 0), so a plot of ``client_id`` shows who
    had control when."""

    model_config = ConfigDict(frozen=True)

    time: float
    client: str
    client_id: int
    priority: int | None = None
    event: str


# -- the robot's sensors, as Foxglove draws them -------------------------------------


class SensorGeometry(typing.NamedTuple):
    """Where a kind of range sensor sits on the body, from the robot's
    description: each sensor's bearing (radians, robot frame, counter-clockwise
    from ahead) and place ``(x, y)`` (m).  ``offsets`` is, when every sensor looks
    straight out from the centre and the bearings are evenly spaced (the
    LABMATE's ring), how far from the centre each one's ranges start, so its scan
    is one LaserScan range a sensor, ``offset + range``; else ``None``, and a scan
    is drawn on a fine fan of :data:`FAN_SLOTS` bearings from the centre, each
    echo where it is (see :meth:`FoxgloveChannels._scan`)."""

    bearings: tuple[float, ...]
    places: tuple[tuple[float, float], ...]
    offsets: tuple[float, ...] | None


class SensorLayout(typing.NamedTuple):
    sonar: SensorGeometry
    infrared: SensorGeometry
    bumpers: tuple[tuple[float, float, float, float], ...]
    """each bumper as a box on the body: centre x, y and size along x, y (m)"""
    body: tuple[float, float, float, float]
    """the body's outline as a box: centre x, y and size along x, y (m)"""


FAN_SLOTS = 720
"""Bearings (half a degree apart) of the scan of sensors that are not one evenly
spaced ring around the centre (a P3-DX's sonars)."""


def _geometry(sensors: Sequence[Sensor]) -> SensorGeometry:
    bearings = tuple(s.bearing for s in sensors)
    places = tuple((s.x, s.y) for s in sensors)
    radial = all(
        abs(x * math.sin(b) - y * math.cos(b)) < 1e-6 and x * math.cos(b) + y * math.sin(b) >= 0
        for (x, y), b in zip(places, bearings, strict=True)
    )
    steps = [b - a for a, b in itertools.pairwise(bearings)]
    even = all(step > 0 for step in steps) and (not steps or max(steps) - min(steps) < 1e-9)
    offsets = tuple(math.hypot(x, y) for x, y in places) if radial and even else None
    return SensorGeometry(bearings, places, offsets)


def _box(points: Sequence[tuple[float, float]]) -> tuple[float, float, float, float]:
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    return (min(xs) + max(xs)) / 2, (min(ys) + max(ys)) / 2, max(xs) - min(xs), max(ys) - min(ys)


@cache
def sensor_geometry(model: str = "labmate") -> SensorLayout:
    """The sensors' and the bumpers' places on the robot ``model`` describes (a
    shipped description's name or a TOML path: the trace header's
    ``config["model"]``)."""
    description = load_description(model)
    boxes = tuple(_box([origin for origin, _ in b.probes()]) for b in description.bumpers)
    return SensorLayout(
        _geometry(description.sonars),
        _geometry(description.infrared),
        boxes,
        _box(description.outline()),
    )


# -- the JSON channels --------------------------------------------------------------


@cache
def record_schema(model: type[BaseModel]) -> dict[str, Any]:
    """The JSON schema of a record channel: pydantic's, and for the sonar and the
    infrared a range may be ``null`` (no echo)."""
    schema = model.model_json_schema()
    if model in (SonarScan, InfraredScan):
        schema["properties"]["ranges"]["items"] = {
            "anyOf": [{"type": "number"}, {"type": "null"}],
            "description": "m; null: no echo",
        }
    return schema


@cache
def _channel_schema(model: type[BaseModel]) -> foxglove.Schema:
    """The Foxglove schema of a JSON channel of ``model``'s records, made once a
    process (a trace opens fifteen such channels)."""
    schema = record_schema(model) if model is not ControlChange else model.model_json_schema()
    data = json.dumps(schema).encode()
    return foxglove.Schema(
        name=schema.get("title", model.__name__), encoding="jsonschema", data=data
    )


def _record_json(record: BaseModel, kind: str) -> bytes:
    """The record as its channel's JSON (bytes), no echo as ``null``."""
    data: bytes = record.__pydantic_serializer__.to_json(record)
    if kind in _NO_ECHO_KINDS:
        data = data.replace(b"Infinity", b"null")
    return data


def log_line(record: BaseModel, ids: dict[str, int]) -> tuple[str, str, int] | None:
    """``(name, words, level)`` of the ``/log`` line for ``record``, in the paper's
    words, or ``None`` if it has none.  Levels are Foxglove's (2 info, 3 warning,
    4 error, 1 debug)."""
    if record.kind not in _LOGGED:  # type: ignore[attr-defined]
        return None
    if isinstance(record, Verdict):
        level = 2 if record.outcome in _ANSWERED else 3
        return record.client, record.log_line(), level
    if isinstance(record, Decision):
        winner = record.winner
        if winner is None:
            return "server", f"Decision {record.id}: nothing chosen", 1
        losers = ", ".join(f"{s.command.name} from {s.client_id}" for s in record.losers)
        words = f"Decision {record.id}: {winner.command.name} from {winner.client_id}"
        words += f" {record.outcome}" if record.outcome is not None else ""
        return "server", words + (f" over {losers}" if losers else ""), 1
    if isinstance(record, Notice):
        who = record.client or ""
        if record.event == "control":
            words = f"Control: client {ids.get(who, 0)} ({who})"
        elif record.event == "emergency":
            words = f"Emergency exit {who}: {record.detail or 'triggered'}"
        else:
            words = " ".join(p for p in (f"{record.event.capitalize()}:", who, record.detail) if p)
        bad = record.event in ("emergency", "deadman", "crash", "stop-failed")
        return "server", words, 4 if record.event == "stop-failed" else 3 if bad else 2
    if isinstance(record, CollisionRecord):
        return "simulator", f"Collision with {', '.join(record.walls)}", 3
    if isinstance(record, TraceEnd):
        return "run", f"Run ended at {record.time:.1f} s: {record.reason}", 2
    return None


_LOGGED = frozenset({"verdict", "decision", "notice", "collision", "end"})
_ANSWERED = frozenset({Outcome.ACCEPTED, Outcome.REJECTED})
"""Verdicts logged at info level (the others at warning)."""


class FoxgloveChannels:
    """Every channel of an MCAP trace, on one Foxglove SDK context, and the turning
    of each record into its messages (:meth:`write`).

    Records come in time order, the header first; each is written at once (no
    buffering beyond the current piece of each path)."""

    def __init__(self, context: foxglove.Context) -> None:
        self._records = {
            kind: foxglove.Channel(
                RECORD_PREFIX + kind,
                message_encoding="json",
                schema=_channel_schema(model),
                context=context,
            )
            for kind, model in _RECORD_MODELS.items()
        }
        # Foxglove's well-known schemas on plain protobuf channels, each message
        # logged as the bytes its own encode() gives: a third of what logging the
        # message object through the SDK's typed channel costs.
        views = {
            topic: foxglove.Channel(
                topic, schema=kind.get_schema(), message_encoding="protobuf", context=context
            )
            for topic, kind in _VIEW_SCHEMAS.items()
        }
        self._view_channels = list(views.values())
        self._world, self._tf, self._paths, self._recent = (
            views[t].base for t in ("/world", "/tf", "/paths", "/paths/recent")
        )
        self._sonar, self._infrared, self._bumpers, self._log = (
            views[t].base for t in ("/sonar", "/infrared", "/bumpers", "/log")
        )
        self._bases = {kind: channel.base for kind, channel in self._records.items()}
        self._control = foxglove.Channel(
            "/control",
            message_encoding="json",
            schema=_channel_schema(ControlChange),
            context=context,
        )
        levels = fm.LogLevel
        self._levels = (levels.Unknown, levels.Debug, levels.Info, levels.Warning, levels.Error)
        self._upright = fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        self._identity = fm.Pose(
            position=fm.Vector3(x=0.0, y=0.0, z=0.0), orientation=self._upright
        )
        self._geometry = sensor_geometry()  # the LABMATE's, until the header names the robot
        self._header: TraceHeader | None = None
        self._header_written = False
        self._stamp_ns, self._stamp = 0, fm.Timestamp(0, 0)
        self._world_message: bytes | None = None
        self._start = Pose(0.0, 0.0, 0.0)
        self._truth = True
        self._ids: dict[str, int] = {}
        self._priorities: dict[str, int] = {}
        raised = fm.Pose(position=fm.Vector3(z=PATH_HEIGHT), orientation=self._upright)
        self._true_path = _Path("true", "world", (0.1, 0.4, 0.9), raised)
        self._odometry_path = _Path("odometry", "odom", (0.9, 0.5, 0.1), raised)
        self._piece_started = self._whole_started = 0.0
        self._closed = False
        self._views: dict[str, Callable[[Any, float, int, fm.Timestamp], None]] = {
            "pose": self._on_pose_record,
            "state": self._on_state,
            "sonar": self._on_sonar,
            "infrared": self._on_infrared,
            "bumpers": self._on_bumpers,
            "notice": self._on_notice,
            "end": self._on_end,
        }

    # -- the entry point ------------------------------------------------------------

    def write(self, record: BaseModel) -> None:
        """Write ``record`` (any trace record) and the views it changes: its JSON on
        its record channel, then what its kind shows (:attr:`_views`), then its
        ``/log`` line if it has one.  Each record costs a few microseconds; the
        views of the frequent kinds (pose, state, sonar, infrared) are built
        directly from the record's numbers."""
        kind: str = record.kind  # type: ignore[attr-defined]
        if kind == "header":
            self._on_header(record)  # type: ignore[arg-type]
            return
        time: float = record.decided_at if kind == "verdict" else record.time  # type: ignore[attr-defined]
        if not self._header_written:
            self._write_header(time)
        ns = round(time * 1e9) if time > 0 else 0
        if ns != self._stamp_ns:  # half the records share the time of the one before
            self._stamp_ns = ns
            self._stamp = fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)
        stamp = self._stamp
        data: bytes = record.__pydantic_serializer__.to_json(record)
        if kind in _NO_ECHO_KINDS:
            data = data.replace(b"Infinity", b"null")
        self._bases[kind].log(data, ns)
        view = self._views.get(kind)
        if view is not None:
            view(record, time, ns, stamp)
        if kind in _LOGGED:
            line = log_line(record, self._ids)
            if line is not None:
                name, words, level = line
                message = fm.Log(
                    timestamp=stamp, level=self._levels[level], message=words, name=name
                )
                self._log.log(message.encode(), ns)

    def _on_pose_record(
        self, record: PoseRecord, time: float, ns: int, stamp: fm.Timestamp
    ) -> None:
        x, y, heading = record.true_pose
        half = heading / 2
        transform = fm.FrameTransform(
            timestamp=stamp,
            parent_frame_id="world",
            child_frame_id="robot",
            translation=fm.Vector3(x=x, y=y),
            rotation=fm.Quaternion(z=math.sin(half), w=math.cos(half)),
        )
        self._tf.log(fm.FrameTransforms(transforms=[transform]).encode(), ns)
        self._true_path.recent.append(fm.Point3(x=x, y=y))
        if time - self._piece_started >= PATH_PIECE:
            self._send_paths(time)

    def _on_state(self, record: RobotState, time: float, ns: int, stamp: fm.Timestamp) -> None:
        odometry = record.pose
        transforms = [_transform(stamp, "odom", odometry, "odometry")]
        if not self._truth:
            transforms.append(_transform(stamp, "odom", odometry, "robot"))
        self._tf.log(fm.FrameTransforms(transforms=transforms).encode(), ns)
        self._odometry_path.add(odometry)
        if time - self._piece_started >= PATH_PIECE:
            self._send_paths(time)

    def _on_sonar(self, record: SonarScan, time: float, ns: int, stamp: fm.Timestamp) -> None:
        scan = self._scan(stamp, record.ranges, self._geometry.sonar)
        if scan is not None:
            self._sonar.log(scan.encode(), ns)

    def _on_infrared(self, record: InfraredScan, time: float, ns: int, stamp: fm.Timestamp) -> None:
        scan = self._scan(stamp, record.ranges, self._geometry.infrared)
        if scan is not None:
            self._infrared.log(scan.encode(), ns)

    def _on_bumpers(self, record: BumperState, time: float, ns: int, stamp: fm.Timestamp) -> None:
        self._bumpers.log(self._bumper_scene(time, record.pressed).encode(), ns)

    def _on_notice(self, record: Notice, time: float, ns: int, stamp: fm.Timestamp) -> None:
        if record.event in ("control", "idle", "stop"):
            self._on_control(record, ns)

    def _on_end(self, record: TraceEnd, time: float, ns: int, stamp: fm.Timestamp) -> None:
        self._send_paths(time, whole=True)

    def close(self) -> None:
        """Send the paths whole (unless the end record did), and close the channels."""
        if not self._closed:
            self._closed = True
            if self._header is not None and not self._header_written:
                self._write_header(0.0)
            if self._true_path.recent or self._odometry_path.recent:
                self._send_paths(self._piece_started, whole=True)
            channels = [*self._records.values(), self._control, *self._view_channels]
            for channel in channels:
                channel.close()
            # The SDK keeps every channel it makes in a module registry (for its
            # foxglove.log); forgotten here, or each trace written would stay.
            registry = getattr(foxglove.channel, "_channels_by_id", {})
            for channel in channels:
                registry.pop(channel.id(), None)

    # -- the views ------------------------------------------------------------------

    def _on_header(self, header: TraceHeader) -> None:
        if self._header is not None:
            raise ValueError("a trace has one header")
        self._header = header
        self._geometry = sensor_geometry(str(header.config.get("model", "labmate")))
        self._ids = {c.name: c.id for c in header.clients}
        self._priorities = {c.name: c.priority for c in header.clients}
        self._truth = header.robot == "sim"
        if header.world is not None:
            s = header.world.start
            self._start = Pose(s.x, s.y, math.radians(s.heading_deg))

    def _write_header(self, time: float) -> None:
        """The header goes out with the first timed record, so a file's time range
        is the run's (a real-time run's clock does not start at 0)."""
        self._header_written = True
        self._piece_started = self._whole_started = time
        if self._header is None:
            raise ValueError("the header comes first")
        self._bases["header"].log(_record_json(self._header, "header"), _ns(time))
        if self._header.world is not None:
            self._world_message = self._world_scene(time, World(self._header.world)).encode()
        self._republish(time)

    def _republish(self, time: float) -> None:
        """The world and the odometry's origin, again: a live viewer that joins late
        has them within :data:`PATH_PIECE`."""
        ns = _ns(time)
        stamp = _stamp(time)
        origin = _transform(stamp, "world", self._start, "odom")
        self._tf.log(fm.FrameTransforms(transforms=[origin]).encode(), ns)
        if self._world_message is not None:
            self._world.log(self._world_message, ns)

    def _send_paths(self, time: float, whole: bool = False) -> None:
        """Each path's recent part, or (every :data:`PATH_WHOLE`, and at the end)
        each whole path, which the recent part then starts over from."""
        stamp, ns = _stamp(time), _ns(time)
        paths = [p for p in (self._true_path, self._odometry_path) if p.whole or p.recent]
        if not paths:
            return
        if whole or time - self._whole_started >= PATH_WHOLE:
            for path in paths:
                path.consolidate()
            wholes = fm.SceneUpdate(entities=[p.entity(stamp, whole=True) for p in paths])
            self._paths.log(wholes.encode(), ns)
            self._whole_started = time
        recent = fm.SceneUpdate(entities=[p.entity(stamp, whole=False) for p in paths])
        self._recent.log(recent.encode(), ns)
        self._piece_started = time
        self._republish(time)

    def _scan(
        self, stamp: fm.Timestamp, ranges: Sequence[float], geometry: SensorGeometry
    ) -> fm.LaserScan | None:
        """A LaserScan from the body's centre; no echo stays infinite (ROS's REP
        117: nothing within range).  An evenly spaced ring: one range a sensor, its
        offset added.  Any other layout: a fan of :data:`FAN_SLOTS` bearings, each
        echo's end point (from its sensor's place, along its bearing) in the slot
        of its bearing from the centre, every other slot NaN (nothing drawn)."""
        bearings, places, offsets = geometry
        if not bearings:
            return None
        if offsets is not None:
            return fm.LaserScan(
                timestamp=stamp,
                frame_id="robot",
                pose=self._identity,
                start_angle=bearings[0],
                end_angle=bearings[-1],
                ranges=list(map(operator.add, ranges, offsets)),
            )
        step = math.tau / FAN_SLOTS
        fan = [math.nan] * FAN_SLOTS
        for r, (x, y), bearing in zip(ranges, places, bearings, strict=False):
            if math.isinf(r):  # no echo: infinite, at the sensor's own bearing
                slot, distance = round((bearing + math.pi) / step) % FAN_SLOTS, math.inf
            else:
                ex, ey = x + r * math.cos(bearing), y + r * math.sin(bearing)
                slot = round((math.atan2(ey, ex) + math.pi) / step) % FAN_SLOTS
                distance = math.hypot(ex, ey)
            if not distance >= fan[slot]:  # the nearer echo where two share a slot
                fan[slot] = distance
        return fm.LaserScan(
            timestamp=stamp,
            frame_id="robot",
            pose=self._identity,
            start_angle=-math.pi,
            end_angle=math.pi - step,
            ranges=fan,
        )

    def _bumper_scene(self, time: float, pressed: Sequence[bool]) -> fm.SceneUpdate:
        red, grey = fm.Color(r=0.9, g=0.1, b=0.1, a=1.0), fm.Color(r=0.5, g=0.5, b=0.5, a=0.5)
        cubes = [
            fm.CubePrimitive(
                pose=fm.Pose(position=fm.Vector3(x=x, y=y, z=0.1), orientation=self._upright),
                size=fm.Vector3(x=max(w, 0.03), y=max(h, 0.03), z=0.1),
                color=red if on else grey,
            )
            for (x, y, w, h), on in zip(self._geometry.bumpers, pressed, strict=False)
        ]
        bx, by, length, width = self._geometry.body
        body = fm.CubePrimitive(
            pose=fm.Pose(position=fm.Vector3(x=bx, y=by, z=0.05), orientation=self._upright),
            size=fm.Vector3(x=length, y=width, z=0.1),
            color=fm.Color(r=0.2, g=0.4, b=0.9, a=0.3),
        )
        return fm.SceneUpdate(
            entities=[
                fm.SceneEntity(
                    timestamp=_stamp(time),
                    frame_id="robot",
                    id="bumpers",
                    frame_locked=True,
                    cubes=[body, *cubes],
                )
            ]
        )

    def _world_scene(self, time: float, world: World) -> fm.SceneUpdate:
        seg = world.segments
        walls = [
            fm.Point3(x=float(x), y=float(y), z=0.0)
            for pair in zip(seg.a, seg.b, strict=True)
            for x, y in pair
        ]
        texts, spheres = [], []

        def marker(
            x: float, y: float, text: str, colour: tuple[float, float, float], size: float
        ) -> None:
            at = fm.Pose(position=fm.Vector3(x=x, y=y, z=0.05), orientation=self._upright)
            spheres.append(
                fm.SpherePrimitive(
                    pose=at,
                    size=fm.Vector3(x=size, y=size, z=0.1),
                    color=fm.Color(r=colour[0], g=colour[1], b=colour[2], a=0.6),
                )
            )
            over = fm.Pose(position=fm.Vector3(x=x, y=y, z=0.4), orientation=self._upright)
            texts.append(
                fm.TextPrimitive(
                    pose=over,
                    billboard=True,
                    font_size=14.0,
                    scale_invariant=True,
                    color=fm.Color(r=0.1, g=0.1, b=0.1, a=1.0),
                    text=text,
                )
            )

        for door in world.doors:
            state = "open" if door.open else "closed"
            colour = (0.1, 0.7, 0.2) if door.open else (0.6, 0.3, 0.1)
            marker(
                float(door.at[0]), float(door.at[1]), f"{door.label} ({state})", colour, door.width
            )
        if world.goal is not None:
            marker(world.goal.x, world.goal.y, "goal", (0.95, 0.75, 0.1), 0.3)
        marker(world.start.x, world.start.y, "start", (0.5, 0.5, 0.5), 0.2)
        return fm.SceneUpdate(
            entities=[
                fm.SceneEntity(
                    timestamp=_stamp(time),
                    frame_id="world",
                    id="world",
                    lines=[
                        fm.LinePrimitive(
                            type=fm.LinePrimitiveLineType.LineList,
                            pose=self._identity,
                            thickness=0.05,
                            points=walls,
                            color=fm.Color(r=0.1, g=0.1, b=0.1, a=1.0),
                        )
                    ],
                    spheres=spheres,
                    texts=texts,
                    metadata=[fm.KeyValuePair(key="world", value=world.name)],
                )
            ]
        )

    def _on_control(self, notice: Notice, ns: int) -> None:
        who = notice.client if notice.event == "control" and notice.client else None
        change = ControlChange(
            time=notice.time,
            client=who or "idle",
            client_id=self._ids.get(who, 0) if who else 0,
            priority=self._priorities.get(who) if who else None,
            event=notice.event,
        )
        self._control.base.log(change.model_dump_json().encode(), ns)


class _Path:
    """One path as the scene draws it, in two parts: ``whole`` (the points up to
    the last :meth:`consolidate`, thinned to at most :data:`PATH_POINTS`) and
    ``recent`` (the points since)."""

    def __init__(
        self, name: str, frame: str, colour: tuple[float, float, float], origin: fm.Pose
    ) -> None:
        self.name, self.frame, self.origin = name, frame, origin
        self.colour = fm.Color(r=colour[0], g=colour[1], b=colour[2], a=1.0)
        self.whole: list[fm.Point3] = []
        self.recent: list[fm.Point3] = []

    def add(self, pose: Pose) -> None:
        self.recent.append(fm.Point3(x=pose.x, y=pose.y))

    def consolidate(self) -> None:
        self.whole += self.recent
        self.recent = []
        if len(self.whole) > PATH_POINTS:  # every other point, the last one kept
            self.whole = self.whole[::-2][::-1]

    def entity(self, stamp: fm.Timestamp, whole: bool) -> fm.SceneEntity:
        """The whole part, or the recent part from the whole part's last point."""
        points = self.whole if whole else self.whole[-1:] + self.recent
        return fm.SceneEntity(
            timestamp=stamp,
            frame_id=self.frame,
            id=f"{self.name}-path" if whole else f"{self.name}-path-recent",
            lines=[
                fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineStrip,
                    pose=self.origin,
                    thickness=0.03,
                    points=points,
                    color=self.colour,
                )
            ],
            metadata=[fm.KeyValuePair(key="path", value=self.name)],
        )


def _transform(stamp: fm.Timestamp, parent: str, pose: Pose, child: str) -> fm.FrameTransform:
    """``child``'s frame at ``pose`` in ``parent``'s: the frames are ``world ->
    robot``, the truth (from the simulator's pose records); ``world -> odom``, where
    the odometry starts (the world's start pose); ``odom -> odometry``, the
    odometry the robot reports (its state readings); without the truth (a serial
    robot) ``odom -> robot`` is the odometry too."""
    half = pose.heading / 2
    return fm.FrameTransform(
        timestamp=stamp,
        parent_frame_id=parent,
        child_frame_id=child,
        translation=fm.Vector3(x=pose.x, y=pose.y),
        rotation=fm.Quaternion(z=math.sin(half), w=math.cos(half)),
    )


def _ns(seconds: float) -> int:
    """Robot seconds as an MCAP log time (ns)."""
    return max(0, round(seconds * 1e9))


def _stamp(seconds: float) -> fm.Timestamp:
    """Robot seconds as a message's timestamp: the very nanoseconds of its log time."""
    return fm.Timestamp(*divmod(_ns(seconds), 1_000_000_000))


# -- the file -----------------------------------------------------------------------


class McapTraceWriter(HoldingWriter):
    """The MCAP :class:`~.trace.TraceWriter`: opened with the header, then
    ``write(record)``, ``flush()`` (ends the current chunk, so what was written so
    far survives the process), ``close(end)``; also a context manager.
    Overwrites ``path``.

    As every :class:`~.trace.HoldingWriter`, it holds the records written and
    turns them into their messages together (at most ``batch`` held), when a
    flush ends a chunk and at the close: a held record is no more at risk than
    one in the chunk being filled, as neither is in the file before the chunk
    ends."""

    def __init__(
        self,
        path: str | Path,
        header: TraceHeader,
        *,
        chunk_size: int = CHUNK_SIZE,
        flush_every: float = SYNC_EVERY,
        batch: int = BATCH_RECORDS,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._context = foxglove.Context()
        # zstd at level 1: as small as the default level here, and faster; on the
        # writing thread, as a run on a busy machine gains nothing from more.
        # (lz4 costs about as much here and makes the file a third larger.)
        options = MCAPWriteOptions(
            chunk_size=chunk_size,
            compression_level=1,
            compression_threads=0,
            profile="commanding-sensors",
        )
        self._writer = foxglove.open_mcap(
            self.path, allow_overwrite=True, context=self._context, writer_options=options
        )
        self._channels = FoxgloveChannels(self._context)
        super().__init__(
            hand_every=flush_every, closed=f"{self.path}: the trace is closed", batch=batch
        )
        self._channels.write(header)

    def _encode(self, records: Sequence[BaseModel]) -> None:
        write = self._channels.write
        for record in records:
            write(record)

    def _hand_over(self) -> None:
        """End the current chunk (at most once every ``flush_every`` s of wall time,
        :data:`~.trace.SYNC_EVERY`: a run asks every quarter of a second of robot
        time, and a chunk each time would be small, compress badly and cost an
        index each); a chunk also ends when it reaches ``chunk_size``."""
        self._writer.flush()

    def _finish(self) -> None:
        """The paths whole, the footer."""
        try:
            self._channels.close()
        finally:
            self._writer.close()


def write_mcap_trace(
    path: str | Path,
    header: TraceHeader,
    records: Iterable[BaseModel],
    end: TraceEnd | None = None,
) -> Path:
    """:func:`~.trace.write_trace`, as MCAP whatever the suffix: ``header``,
    ``records`` and last ``end`` (without it the trace reads back as incomplete);
    returns the path."""
    with McapTraceWriter(path, header) as writer:
        for record in records:
            if isinstance(record, TraceEnd):
                raise ValueError("the end record goes in write_mcap_trace's end, not its records")
            writer.write(record)
        writer.close(end)
    return Path(path)


def _messages(path: Path) -> Iterator[tuple[str, bytes]]:
    """``(topic, data)`` of each record channel's message in file order, up to the
    last complete chunk; raises :class:`_Cut` where the file stops making sense."""
    broken = (mcap.exceptions.McapError, struct.error, ValueError, EOFError, zstandard.ZstdError)
    topics: dict[int, str] = {}
    with path.open("rb") as stream:
        if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise _NotMcap("not an MCAP file (it does not start as one)")
        stream.seek(0)
        records = mcap.stream_reader.StreamReader(stream, validate_crcs=True).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except broken as error:
                raise _Cut(str(error) or type(error).__name__) from None
            if isinstance(record, mcap.records.Channel):
                topics[record.id] = record.topic
            elif isinstance(record, mcap.records.Message):
                topic = topics.get(record.channel_id, "")
                if topic.startswith(RECORD_PREFIX):
                    yield topic, record.data


class _Cut(CommandingSensorsError):
    """The file ends (or breaks) before its footer."""


class _NotMcap(CommandingSensorsError):
    """The file is not MCAP at all."""


def read_mcap_trace(path: str | Path) -> Trace:
    """:func:`~.trace.read_trace` for an MCAP trace: the same :class:`Trace`.

    A file cut short (a run killed mid-way) is read up to its last complete chunk
    and raises :class:`McapTraceError` saying so, with those records in
    ``error.trace``; a file cut exactly after the end record's chunk but before
    the footer says so too."""
    path = Path(path)
    header: TraceHeader | None = None
    records: list[AnyRecord] = []
    end: TraceEnd | None = None
    number = 0

    def bad(why: str) -> McapTraceError:
        partial = Trace(header, records, end) if header is not None else None
        return McapTraceError(str(path), number, why, partial)

    messages = _messages(path)
    while True:
        try:
            topic, data = next(messages)
        except StopIteration:
            break
        except _NotMcap as error:
            raise McapTraceError(str(path), 0, str(error), None) from None
        except _Cut as cut:
            number = 0
            why = f"cut short after {len(records) + (header is not None)} records ({cut})"
            raise bad(why + ": the run or the file stopped; its complete chunks are read") from None
        number += 1
        kind = topic[len(RECORD_PREFIX) :]
        if kind in _NO_ECHO_KINDS:
            data = data.replace(b"null", b"Infinity")
        try:
            record = parse_record(data)
        except (ValidationError, ValueError) as error:
            raise bad(_why(error)) from None
        if record.kind != kind:
            raise bad(f"a {record.kind} record on {topic}")
        if isinstance(record, TraceHeader):
            if header is not None:
                raise bad("a second header")
            if record.version > TRACE_VERSION:
                raise bad(f"trace version {record.version} is newer than {TRACE_VERSION}")
            header = record
        elif header is None:
            raise bad("the first record is not a header")
        elif end is not None:
            raise bad("a record after the end record")
        elif isinstance(record, TraceEnd):
            end = record
        else:
            records.append(record)
    if header is None:
        raise McapTraceError(str(path), 1, "empty trace: no header", None)
    return Trace(header, records, end)
