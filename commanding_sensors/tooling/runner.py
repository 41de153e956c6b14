"""Running an experiment: a world, a set of clients, a robot, and what to show.

An :class:`Experiment` says what to run (its world file, the clients it attaches
to the sensing task, how long, and what success means); :func:`run` runs it on the
simulator or on a serial robot and returns a :class:`RunResult` (with a trace path,
the trace is written as the run goes and the result keeps only what its judgement
needs); :func:`main` is the command line every ``examples.experimentN`` shares::

    python -m examples.experiment1 [--seed N] [--realtime] [--duration S]
        [--robot sim | serial:PORT[@BAUD] | pioneer:PORT[@BAUD] | pioneer:tcp://HOST:PORT
                 | create2:PORT]
        [--model labmate | p3dx | create2 | FILE.toml] [--world FILE]
        [--client MODULE:CLASS[:PRIORITY] [KEY=VALUE ...]] ...
        [--plot PATH] [--trace PATH] [--out DIR] [--quiet] [--no-noise]
        [--live [--live-port PORT]]

Every option, and every output path, is checked before the run: a bad one is one
line and exit status 2.  It prints the client roster, one line per verdict in the
paper's style (``Accepted TURN-LEFT from 1``), then a summary.  Copy an example to
make your own.
"""

from __future__ import annotations

import argparse
import array
import asyncio
import contextlib
import hashlib
import heapq
import inspect
import itertools
import logging
import math
import os
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, NoReturn, Protocol

import numpy as np
from pydantic import BaseModel

from .. import clock
from ..body import to_world, to_world_pose
from ..commands import Outcome, Verdict
from ..description import DescriptionError, RobotDescription, load_description
from ..errors import CommandingSensorsError
from ..frames import Reactor
from ..robot import Pose, Robot, RobotError, RobotState
from ..sensing import SensorHub
from ..serial.messages import WORLD_DIGEST_SIZE, Welcome
from ..server import Decision, Notice, Server, ServerRecord, Subscription
from ..sim import SimConfig, SimulatedRobot, Telemetry, World, WorldError
from ..sim.sensors import SonarConfig
from ..sim.telemetry import PoseRecord
from .figures import FiguresUnavailable, plot_trace
from .live import LiveView, open_live_view
from .trace import (
    TRACE_FORMATS,
    AnyRecord,
    ClientEntry,
    RecordSink,
    Trace,
    TraceEnd,
    TraceError,
    TraceHeader,
    TraceWriter,
    TracingRobot,
    foxglove_missing,
    load_trace,
    missing_extra,
    open_trace,
)

__all__ = [
    "Experiment",
    "OutputError",
    "RunError",
    "RunResult",
    "TraceStream",
    "execute",
    "main",
    "plan_outputs",
    "run",
    "run_sync",
    "world_identity",
]

logger = logging.getLogger("commanding_sensors.tooling.runner")


@dataclass(frozen=True)
class Experiment:
    """What to run.

    ``clients(world, description)`` makes the reactors to attach for the robot
    the run's ``--model`` describes, highest priority first (the roster's order);
    one written for the LABMATE alone may take the world only.
    ``finished(pose, clients)`` may end the run early (the goal
    reached, a door passed): it gets the best pose known (the truth on the
    simulator, the odometry in the world frame over a serial link) and the
    reactors.  ``check(result)`` returns what went wrong, empty on success.
    ``start_jitter`` (metres, degrees): on the simulator each seed puts the robot
    at the world's start give or take up to this much, as no robot is ever put
    down exactly; the robot still believes it is exactly at the start.
    """

    name: str
    title: str
    world: Path
    clients: Callable[..., Sequence[Reactor]]
    duration: float = 120.0
    check: Callable[[RunResult], list[str]] = lambda result: []
    finished: Callable[[Pose, Sequence[Reactor]], bool] | None = None
    start_jitter: tuple[float, float] = (0.03, 0.5)


@dataclass
class RunResult:
    experiment: Experiment
    seed: int
    world: World
    trace: Trace
    sim_seconds: float
    wall_seconds: float
    failures: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    """What could not be judged (e.g. anything needing the truth, over serial)."""
    trace_path: Path | None = None
    plot_path: Path | None = None
    tallies: Tallies | None = None
    """A run that wrote its trace as it went counts its verdicts and its control
    spans here, as they pass, instead of keeping every verdict and notice."""
    poses: np.ndarray | None = None
    """A run that wrote its trace as it went keeps its path here, not as records:
    the true poses (simulator) or the odometry (serial, in the robot's frame), one
    ``(x, y, heading)`` row each."""

    @property
    def success(self) -> bool:
        return not self.failures

    @property
    def has_truth(self) -> bool:
        """True when the run knows the true pose (the simulator), not only odometry."""
        return bool(self.trace.of_kind("pose")) or (
            self.poses is not None and len(self.poses) > 0 and self.trace.header.robot == "sim"
        )

    @property
    def collisions(self) -> int:
        """Collisions on the simulator; over a serial link, the bumper contacts (the
        times the ``bumpers`` emergency exit fired)."""
        if self.has_truth:
            return len(self.trace.of_kind("collision"))
        return sum(
            1
            for n in self.trace.of_kind("notice")
            if n.event == "emergency" and n.client == "bumpers"
        )

    @property
    def true_path(self) -> list[Pose]:
        """The true poses (simulator only; empty for a serial robot)."""
        if self.poses is not None:
            return [Pose(*row) for row in self.poses.tolist()] if self.has_truth else []
        return [p.true_pose for p in self.trace.of_kind("pose")]

    @property
    def odometry_path(self) -> list[Pose]:
        """The odometry of every state reading, in the world frame."""
        if self.poses is not None and not self.has_truth:
            poses = self.poses
        else:
            poses = np.reshape([s.pose for s in self.trace.of_kind("state")], (-1, 3))
        return [Pose(*p) for p in to_world(self.world.start, poses).tolist()]

    @property
    def path(self) -> list[Pose]:
        """The true path where it is known (the simulator), else the odometry path."""
        return self.true_path or self.odometry_path

    @property
    def distance(self) -> float:
        path = self.path
        return sum(math.dist(a[:2], b[:2]) for a, b in itertools.pairwise(path))

    def verdict_counts(self) -> dict[str, Counter[str]]:
        if self.tallies is not None:
            return self.tallies.counts
        tallies = Tallies()
        for verdict in self.trace.verdicts:
            tallies.add(verdict)
        return tallies.counts

    def control_share(self) -> dict[str, float]:
        """The share of the run each client was in control (idle not counted)."""
        tallies = self.tallies
        if tallies is None:
            tallies = Tallies()
            for notice in self.trace.of_kind("notice"):
                tallies.add(notice)
        return tallies.shares(self.trace.end.time if self.trace.end else math.inf)

    def took_over(self, client_id: int, loser_id: int | None = None) -> bool:
        """True if client ``client_id`` won a decision (against ``loser_id``'s command
        when given): the log's ``Accepted ... from 1`` with ``Rejected ... from 2``."""
        for decision in self.trace.decisions:
            winner = decision.winner
            if winner is None or winner.client_id != client_id:
                continue
            if decision.outcome is not Outcome.ACCEPTED:
                continue
            if loser_id is None or any(s.client_id == loser_id for s in decision.losers):
                return True
        return False


def world_identity(world: World) -> tuple[str, bytes]:
    """A world's name and digest (the first 8 bytes of the SHA-256 of its
    validated contents, so the same walls in another layout of the file match):
    what the serial emulator announces at ``HELLO`` and a run checks."""
    digest = hashlib.sha256(world.spec.model_dump_json().encode("utf-8")).digest()
    return world.spec.name, digest[:WORLD_DIGEST_SIZE]


def check_served_world(welcome: Welcome | None, world: World, robot: str) -> None:
    """Refuse (:class:`RobotError`) to run in ``world`` on a serial robot whose
    ``WELCOME`` announced another world; a robot that announces none (a real one)
    is taken as it is."""
    if welcome is None or not welcome.digest:
        return
    name, digest = world_identity(world)
    if welcome.digest != digest:
        raise RobotError(
            f"{robot} serves the world {welcome.world!r} ({welcome.digest.hex()}), not this "
            f"run's {name!r} ({digest.hex()}): start the emulator with this run's world "
            "(--experiment NAME or --world FILE)"
        )


def jittered(start: Pose, seed: int, jitter: tuple[float, float]) -> Pose:
    """``start`` moved by up to ``jitter`` (metres, degrees), drawn from ``seed``."""
    rng = np.random.default_rng([seed, 0x5EED])
    dx, dy = rng.uniform(-jitter[0], jitter[0], size=2)
    dh = math.radians(float(rng.uniform(-jitter[1], jitter[1])))
    return Pose(start.x + float(dx), start.y + float(dy), start.heading + dh)


def default_model(robot: str) -> str:
    """The description a robot spec implies: a Pioneer is a P3-DX and a Create 2 a
    Create 2 unless told otherwise; anything else the paper's LABMATE."""
    kind = robot.partition(":")[0]
    return {"pioneer": "p3dx", "create2": "create2"}.get(kind, "labmate")


class Driven(Robot, Protocol):
    """A robot that is entered and left (``async with``): the simulator or a driver."""

    async def __aenter__(self) -> Any: ...

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> Any: ...


def open_robot(spec: str, sim: SimulatedRobot, description: RobotDescription) -> Driven:
    """The robot a ``--robot`` spec names (not yet entered): ``sim`` is ``sim``
    itself; a serial LABMATE or a Pioneer (described by ``description``) is a new
    driver on the port the spec names."""
    kind, port, baud = parse_robot(spec)
    if kind == "sim" or port is None:
        return sim
    if kind == "pioneer":
        from ..pioneer import PioneerRobot

        # Every Pioneer starts at 9600 baud; @BAUD asks it for another (HOSTBAUD).
        return PioneerRobot(
            port, 9600, switch_baud=None if baud == 9600 else baud, description=description
        )
    if kind == "create2":
        from ..create2 import Create2Robot

        return Create2Robot(port, baud)
    from ..serial import SerialRobot

    return SerialRobot(port, baud)


def parse_robot(spec: str) -> tuple[str, str | None, int]:
    """``sim``, ``serial:PORT[@BAUD]``, ``pioneer:PORT[@BAUD]`` (ARCOS; PORT may be
    ``tcp://HOST:PORT``) or ``create2:PORT[@BAUD]`` (an iRobot Create 2 over its Open
    Interface, 115200 baud by default) -> (kind, port, baud)."""
    if spec == "sim":
        return "sim", None, 0
    for kind, default_baud in (("serial", 9600), ("pioneer", 9600), ("create2", 115200)):
        if spec.startswith(f"{kind}:") and len(spec) > len(kind) + 1:
            port, _, baud = spec[len(kind) + 1 :].partition("@")
            if baud and not baud.isdigit():
                raise ValueError(f"--robot: baud rate {baud!r} is not a number")
            return kind, port, int(baud) if baud else default_baud
    raise ValueError(
        f"--robot: {spec!r} is neither 'sim', 'serial:PORT[@BAUD]', 'pioneer:PORT[@BAUD]' "
        "nor 'create2:PORT[@BAUD]'"
    )


class Tallies:
    """What a run's summary counts, counted as its records pass: the verdicts of
    each client by outcome, and how long each client was in control (from the
    ``control`` notices to the next ``control``, ``idle`` or ``stop``)."""

    def __init__(self) -> None:
        self.counts: dict[str, Counter[str]] = {}
        self.spans: dict[str, float] = {}
        self._current: tuple[str, float] | None = None

    def add(self, record: AnyRecord) -> None:
        if isinstance(record, Verdict):
            self.counts.setdefault(record.client, Counter())[record.outcome.value] += 1
        elif isinstance(record, Notice) and record.event in ("control", "idle", "stop"):
            self._close(record.time)
            if record.event == "control" and record.client is not None:
                self._current = (record.client, record.time)

    def _close(self, now: float) -> None:
        if self._current is not None:
            name, since = self._current
            self.spans[name] = self.spans.get(name, 0.0) + now - since
        self._current = None

    def shares(self, end: float) -> dict[str, float]:
        """Each client's share of the time someone was in control, up to ``end``."""
        spans = dict(self.spans)
        if self._current is not None and math.isfinite(end):
            name, since = self._current
            spans[name] = spans.get(name, 0.0) + end - since
        total = sum(spans.values()) or 1.0
        return {name: share / total for name, share in spans.items()}


class TraceStream:
    """A run's records, gathered from their three sources as the run goes: the
    simulator's truth (``telemetry``: poses, collisions, placements), the readings
    the clients were given (``tracing``) and the server's records (``records``).

    Each :meth:`tick` takes what the sources hold (so they stay small), holds back
    the last :data:`HOLDBACK` seconds (a source may still add records a little
    older than the newest), and writes the rest in time order to ``writer`` (the
    trace file) and to each of ``viewers`` (a live view: the stream is the one
    consumer of the sources, so whoever else wants the records is fed from here)
    and flushes them; :meth:`close` closes them all.  ``kept`` is what the run's
    in-memory :class:`Trace` holds: every
    record when ``keep`` is ``None``; else the kinds in ``keep``, of the decisions
    the first :data:`DECISIONS_EACH` of each kind of contest (who won, with which
    command, against whom: enough to tell whether a client ever took over; the
    trace holds them all), of the notices not the frequent ones
    (:data:`FREQUENT_NOTICES`; control is counted in ``tallies`` with the
    verdicts), and the path
    (the ``path`` kind's poses: ``pose`` records' true poses, or ``state``
    readings' odometry) is then kept as three numbers a pose in ``poses``, so a
    long run's memory stays flat.
    """

    HOLDBACK = 0.5
    """s of robot time a record waits before it is written"""

    def __init__(
        self,
        telemetry: Telemetry | None,
        tracing: TracingRobot,
        records: list[ServerRecord],
        keep: frozenset[str] | None = None,
        path: str = "pose",
    ) -> None:
        self.telemetry = telemetry
        self.tracing = tracing
        self.records = records
        self.keep = keep
        self.path_kind = path
        self.poses = array.array("d")
        self.tallies = Tallies()
        self._contests: Counter[tuple[int | None, str, frozenset[int]]] = Counter()
        self.writer: TraceWriter | None = None
        self.viewers: list[RecordSink] = []
        self.kept: list[AnyRecord] = []
        self._pending: list[tuple[float, int, AnyRecord]] = []
        self._count = itertools.count()  # ties in time keep their order

    def _take(self) -> None:
        fresh: list[AnyRecord] = []
        if self.telemetry is not None:
            queue = self.telemetry.records
            while queue:
                truth = queue.popleft()
                if truth.kind in TRUTH:
                    fresh.append(truth)
        fresh.extend(self.tracing.readings)
        self.tracing.readings.clear()
        fresh.extend(self.records)
        self.records.clear()
        for record in fresh:
            heapq.heappush(self._pending, (_time_of(record), next(self._count), record))

    def tick(self, now: float) -> None:
        """Write (and flush) what is older than ``now`` less the holdback."""
        self._release(now - self.HOLDBACK)

    def drain(self) -> None:
        """Write everything gathered so far (the run is over)."""
        self._release(math.inf)

    def _worth_keeping(self, record: AnyRecord) -> bool:
        if isinstance(record, Decision):
            winner = record.winner
            contest = (
                None if winner is None else winner.client_id,
                "" if winner is None else winner.command.name,
                frozenset(loser.client_id for loser in record.losers),
            )
            self._contests[contest] += 1
            return self._contests[contest] <= DECISIONS_EACH
        if isinstance(record, Notice):
            return record.event not in FREQUENT_NOTICES
        return True

    def close(self, end: TraceEnd | None) -> None:
        """Close the trace file and the viewers, with ``end`` (``None``: the run
        did not get that far); each is closed even if one fails."""
        sinks = self._sinks()
        self.writer, self.viewers = None, []
        with contextlib.ExitStack() as closing:
            for sink in sinks:
                closing.callback(sink.close, end)

    def _sinks(self) -> list[RecordSink]:
        return [self.writer, *self.viewers] if self.writer is not None else list(self.viewers)

    def _release(self, until: float) -> None:
        self._take()
        pending = self._pending
        sinks = self._sinks()
        while pending and pending[0][0] <= until:
            record = heapq.heappop(pending)[2]
            for sink in sinks:
                sink.write(record)
            self.tallies.add(record)
            if self.keep is None:
                self.kept.append(record)
            elif record.kind in self.keep and self._worth_keeping(record):
                self.kept.append(record)
            elif record.kind == self.path_kind:
                if isinstance(record, PoseRecord):
                    self.poses.extend(record.true_pose)
                elif isinstance(record, RobotState):
                    self.poses.extend(record.pose)
        for sink in sinks:
            sink.flush()


TRUTH = frozenset({"pose", "collision", "placed"})
"""The kinds of the simulator's records a trace holds (its readings come from the
tracing robot, what the clients were given)."""

FREQUENT_NOTICES = frozenset({"control", "idle", "lock", "unlock", "release"})
"""Notices a run that writes its trace leaves to the trace (an emergency is kept:
over a serial link the bumpers' are its collisions)"""

DECISIONS_EACH = 20
"""How many decisions of each kind of contest a run that writes its trace keeps"""

JUDGED = frozenset({"collision", "placed", "decision", "notice"})
"""What a run that writes its trace keeps in memory as records for its judgement
and summary (not the readings, most of a trace); its path it keeps as numbers."""


async def run(
    experiment: Experiment,
    *,
    seed: int = 1,
    duration: float | None = None,
    robot: str = "sim",
    model: str | Path | None = None,
    realtime: bool = False,
    sonar_noise: bool = True,
    quiet: bool = True,
    progress: bool = False,
    live: bool = False,
    foxglove_port: int | None = None,
    partial: list[RunResult] | None = None,
    world: World | str | Path | None = None,
    extra: Sequence[tuple[Reactor, int | None]] = (),
    trace: str | Path | None = None,
) -> RunResult:
    """Run ``experiment`` once (inside a running loop of the right time mode).

    ``world`` replaces the experiment's own (its criteria are then skipped, and
    the result's notes say so); ``extra`` adds clients of one's own after the
    experiment's, each with its priority (``None``: its own).  ``trace``: write the
    trace there as the run goes (flushed every :attr:`TraceStream.HOLDBACK` s or
    so of robot time, so a crash or a kill keeps what was collected); the
    result's in-memory trace then holds only what its judgement needs
    (:data:`JUDGED`), so a long run's memory stays flat.

    If the run is cancelled (Ctrl-C), what it collected so far is appended to
    ``partial`` as a result whose trace ends with reason ``interrupted``, and the
    cancellation goes on.  ``model``: the robot's description (a shipped name or
    a TOML path), for the simulator and the clients alike (default: ``p3dx`` on a
    Pioneer, else ``labmate``).  ``foxglove_port`` serves the run live to Foxglove
    (:mod:`.foxglove_live`, fed by the trace stream like the file; 0: any free
    port); a port that cannot be served leaves the run going without it."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise RunError(f"seed: a whole number from 0, got {seed!r}")
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise RunError(f"duration: a finite number of seconds above 0, got {duration!r}")
    own_world = world is None
    if isinstance(world, World):
        pass
    else:
        world = World.from_toml(experiment.world if world is None else world)
    duration = experiment.duration if duration is None else duration
    kind = parse_robot(robot)[0]
    model = default_model(robot) if model is None else model
    description = load_description(model)
    config = SimConfig(sonar=SonarConfig(noise=None if sonar_noise else 0.0))
    sim = SimulatedRobot(
        world, seed=seed, realtime=realtime, config=config, description=description
    )
    start = world.start
    if kind == "sim" and any(experiment.start_jitter):
        start = jittered(world.start, seed, experiment.start_jitter)
        sim.place(*start)
    low_level = open_robot(robot, sim, description)
    tracing = TracingRobot(low_level)
    records: list[ServerRecord] = []
    keep = None if trace is None else JUDGED
    stream = TraceStream(
        sim.telemetry if kind == "sim" else None,
        tracing,
        records,
        keep,
        path="pose" if kind == "sim" else "state",
    )
    loop = asyncio.get_running_loop()
    started_wall, started = time.perf_counter(), loop.time()
    echo: logging.Handler | None = None
    server_log = logging.getLogger("commanding_sensors.server")
    if not quiet:
        echo = logging.StreamHandler(sys.stdout)  # the server's lines, as the paper printed them
        echo.setFormatter(logging.Formatter("%(message)s"))
        server_log.addHandler(echo)
        server_log.setLevel(logging.INFO)
        server_log.propagate = False  # printed once, here, not again by the root's handler
    roster: list[ClientEntry] = []
    reason = "duration"

    def header() -> TraceHeader:
        return TraceHeader(
            experiment=experiment.name,
            seed=seed,
            robot=robot,
            world=world.spec,
            clients=tuple(roster),
            config={
                "duration": duration,
                "realtime": realtime,
                "sonar_noise": sonar_noise,
                "start": list(start),
                "model": str(model),
            },
        )

    def finish(reason: str) -> RunResult:
        stream.drain()
        end = TraceEnd(time=loop.time(), reason=reason)
        if stream.writer is None and trace is not None:
            stream.writer = open_trace(trace, header())  # it ended before it began
            stream.drain()
        stream.close(end)
        result = RunResult(
            experiment=experiment,
            seed=seed,
            world=world,
            trace=Trace(header(), stream.kept, end=end),
            sim_seconds=loop.time() - started,
            wall_seconds=time.perf_counter() - started_wall,
            trace_path=None if trace is None else Path(trace),
            poses=None if keep is None else np.reshape(stream.poses, (-1, 3)),
            tallies=None if keep is None else stream.tallies,
        )
        if own_world:
            result.failures = experiment.check(result)
        else:
            if result.collisions:
                result.failures.append(f"{result.collisions} collisions")
            result.notes.append(
                f"{experiment.name}'s own criteria skipped: they need its world "
                f"({experiment.world.name}); judged: no collision"
            )
        return result

    # Built before anything starts: a client that cannot read this robot says so
    # (DescriptionError) while there is nothing to stop yet.
    reactors = [*experiment_clients(experiment, world, description)]
    try:
        async with contextlib.AsyncExitStack() as stack:
            if kind == "sim":
                await stack.enter_async_context(sim)
            else:
                await stack.enter_async_context(low_level)
                check_served_world(getattr(low_level, "welcome", None), world, robot)
            # Entered before the server, so it ends after it: the collector's stream
            # closes when the server stops.
            tasks = await stack.enter_async_context(asyncio.TaskGroup())
            server = await stack.enter_async_context(Server(tracing, seed=seed))
            tasks.create_task(_collect(server.subscribe(), records), name="trace-collector")
            hub = await stack.enter_async_context(SensorHub(server))
            chosen: list[tuple[Reactor, int | None]] = [(r, None) for r in reactors]
            for reactor, priority in [*chosen, *extra]:
                client = hub.attach(reactor, priority=priority).client
                roster.append(ClientEntry(name=client.name, id=client.id, priority=client.priority))
            reactors.extend(reactor for reactor, _ in extra)
            if trace is not None:
                stream.writer = open_trace(trace, header())
            if foxglove_port is not None:
                from .foxglove_live import FoxgloveLive, LiveViewError

                try:
                    fox = FoxgloveLive(header(), port=foxglove_port)
                except LiveViewError as error:
                    print(f"Foxglove live view off ({error})", file=sys.stderr)
                else:
                    stream.viewers.append(fox)
                    print(f"Foxglove live view: {fox.url}", file=sys.stderr)
            view: LiveView | str | None = open_live_view(world, description) if live else None
            if isinstance(view, str):
                print(f"live view off ({view}); the trace and figure go to files", file=sys.stderr)
            elif view is not None:
                watched = LiveView.run(
                    view,
                    pose=lambda: sim.true_pose if kind == "sim" else _odometry(server),
                    scan=lambda: hub.latest.sonar if hub.latest is not None else None,
                    active=lambda: server.active_client,
                )
                live_task = tasks.create_task(watched, name="live-view")
                stack.callback(live_task.cancel)
            deadline = started + duration
            next_progress = started + 5.0
            while loop.time() < deadline:
                await asyncio.sleep(min(0.25, deadline - loop.time()))
                stream.tick(loop.time())
                if progress and loop.time() >= next_progress:
                    next_progress += 5.0
                    print(f"... {loop.time() - started:.0f} of {duration:.0f} s", file=sys.stderr)
                finished = experiment.finished
                if finished is not None:
                    pose = (
                        sim.true_pose
                        if kind == "sim"
                        else to_world_pose(world.start, _odometry(server))
                    )
                    if finished(pose, reactors):
                        reason = "finished"
                        break
    except asyncio.CancelledError:
        result = finish("interrupted")
        if partial is not None:
            partial.append(result)
        raise
    except BaseException:
        with contextlib.suppress(Exception):  # what was collected, up to the error
            stream.drain()
        stream.close(TraceEnd(time=loop.time(), reason="error"))
        raise
    finally:
        if echo is not None:
            server_log.removeHandler(echo)
            server_log.propagate = True
    return finish(reason)


class RunError(CommandingSensorsError, ValueError):
    """A run's option is out of range (named, with the value)."""


def experiment_clients(
    experiment: Experiment, world: World, description: RobotDescription
) -> Sequence[Reactor]:
    """The experiment's reactors for this robot (see :class:`Experiment`)."""
    if len(inspect.signature(experiment.clients).parameters) >= 2:
        return experiment.clients(world, description)
    return experiment.clients(world)


def _odometry(server: Server) -> Pose:
    return server.state.pose if server.state is not None else Pose(0.0, 0.0, 0.0)


async def _collect(stream: Subscription, records: list[ServerRecord]) -> None:
    async for record in stream:
        records.append(record)


def _time_of(record: BaseModel) -> float:
    if isinstance(record, Verdict):
        return record.decided_at
    value = getattr(record, "time", 0.0)
    return float(value)


def run_sync(experiment: Experiment, **options: Any) -> RunResult:
    """:func:`run` on a new loop of the right time mode (virtual unless realtime)."""
    realtime = bool(options.get("realtime", False))
    if options.get("robot", "sim") != "sim":
        realtime = options["realtime"] = True  # virtual time cannot wait for a wire
    return clock.run(run(experiment, **options), realtime=realtime)


def summary(result: RunResult) -> str:
    lines = [
        "",
        f"== {result.experiment.name}: {result.experiment.title}",
        f"seed {result.seed}; {result.sim_seconds:.1f} s of robot time in "
        f"{result.wall_seconds:.2f} s of wall time",
        f"distance travelled: {result.distance:.2f} m; "
        + (
            f"collisions: {result.collisions}"
            if result.has_truth
            else f"bumper contacts: {result.collisions} (odometry only: no truth over serial)"
        ),
    ]
    for name, counts in result.verdict_counts().items():
        lines.append(
            f"  {name}: {counts['accepted']} accepted, {counts['rejected']} rejected"
            + "".join(f", {counts[o]} {o}" for o in ("expired", "refused", "failed") if counts[o])
        )
    lines.extend(f"  note: {note}" for note in result.notes)
    interrupted = result.trace.end is not None and result.trace.end.reason == "interrupted"
    if interrupted:
        lines.append(f"result: interrupted after {result.sim_seconds:.1f} s (not judged)")
    elif result.success:
        lines.append("result: success")
    else:
        lines.append("result: FAILED: " + "; ".join(result.failures))
    return "\n".join(lines)


def positive_seconds(text: str) -> float:
    """An argparse type: a finite number of seconds above zero."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: give a finite number of seconds above 0")
    return value


def seed_number(text: str) -> int:
    """An argparse type: a seed, a whole number from 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value}: give a whole number from 0")
    return value


def robot_spec(text: str) -> str:
    """An argparse type: ``sim``, ``serial:PORT[@BAUD]`` or ``pioneer:PORT[@BAUD]``,
    a port that is a path existing now (a URL such as ``socket://`` or ``tcp://``
    is left to the link)."""
    try:
        kind, port, _ = parse_robot(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error).removeprefix("--robot: ")) from None
    if kind != "sim" and port is not None and "://" not in port:
        if port.startswith(("/", ".")) and not Path(port).exists():
            raise argparse.ArgumentTypeError(f"{text!r}: the port {port} does not exist")
    return text


def model_spec(text: str) -> str:
    """An argparse type: a shipped robot description's name or a TOML file, loaded
    now so that a bad one is refused before the run."""
    try:
        load_description(text)
    except DescriptionError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


class Parser(argparse.ArgumentParser):
    """An argument parser whose complaint is one line (and exit status 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message} (--help lists the options)\n")


FIGURE_SUFFIXES = (".png", ".pdf", ".svg")
"""What a figure may be written as (by its path's suffix)."""


class OutputError(CommandingSensorsError, ValueError):
    """An output path that cannot be written (or would overwrite an input)."""


def prepare_output(path: Path, what: str) -> Path:
    """Check that ``path`` can be written, before the run: its folder exists (only
    its last level is made, and only if the folder above it exists), it is not a
    folder, and it may be written.  Raises :class:`OutputError` naming it."""
    folder = path.parent
    if not folder.exists():
        if not folder.parent.is_dir():
            raise OutputError(f"{what} {path}: the folder {folder.parent} does not exist")
        try:
            folder.mkdir()
        except OSError as error:
            raise OutputError(f"{what} {path}: cannot make {folder}: {error.strerror}") from None
    if not folder.is_dir():
        raise OutputError(f"{what} {path}: {folder} is not a folder")
    if path.is_dir():
        raise OutputError(f"{what} {path}: is a folder")
    if not os.access(folder, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise OutputError(f"{what} {path}: cannot be written (permission denied)")
    return path


def figure_path(plot: Path | str, name: str) -> Path:
    """Where ``--plot PATH`` writes: into it as ``name`` when it is a folder (or
    ends with ``/``), with ``.png`` added when it has no suffix; a suffix not in
    :data:`FIGURE_SUFFIXES` raises :class:`OutputError`."""
    text = str(plot)
    path = Path(plot)
    if text.endswith(("/", os.sep)) or path.is_dir():
        return path / name
    if not path.suffix:
        return path.with_suffix(".png")
    if path.suffix.lower() not in FIGURE_SUFFIXES:
        known = ", ".join(FIGURE_SUFFIXES)
        raise OutputError(f"figure {path}: {path.suffix} is not a figure format ({known})")
    return path


def trace_path_checked(path: Path) -> Path:
    """``path`` as a trace: its suffix names a trace format (``.jsonl``, ``.mcap``)
    whose extra, if it needs one, is installed."""
    if path.suffix.lower() not in TRACE_FORMATS:
        known = ", ".join(sorted(TRACE_FORMATS))
        raise OutputError(f"trace {path}: a trace is written as {known}")
    why = missing_extra(path)
    if why is not None:
        raise OutputError(f"trace {path}: {why}")
    return path


def plan_outputs(
    trace: Path | None,
    plot: Path | None,
    out: Path,
    stem: str,
    inputs: Sequence[Path] = (),
) -> tuple[Path, Path]:
    """The trace and the figure a run writes, checked before it starts: ``trace``
    or ``out/STEM.jsonl``; ``plot`` (see :func:`figure_path`) or the trace's path
    with ``.png``.  Neither may be an input, nor the other.  Raises
    :class:`OutputError`."""
    trace_path = trace_path_checked(trace or out / f"{stem}.jsonl")
    plot_path = trace_path.with_suffix(".png") if plot is None else figure_path(plot, f"{stem}.png")
    if _same(trace_path, plot_path):
        raise OutputError(f"figure {plot_path}: the same file as the trace")
    for path, what in ((trace_path, "trace"), (plot_path, "figure")):
        if any(_same(path, given) for given in inputs):
            raise OutputError(f"{what} {path}: would overwrite an input")
        prepare_output(path, what)
    return trace_path, plot_path


def _same(a: Path, b: Path) -> bool:
    return a.resolve() == b.resolve()


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While inside, SIGTERM is handled like Ctrl-C (SIGINT): the run stops, its
    trace is closed with reason ``interrupted``, and the summary is printed."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: object) -> None:
        signal.raise_signal(signal.SIGINT)

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def add_robot_options(parser: argparse.ArgumentParser, robot: str | None = None) -> None:
    """``--robot`` (default ``robot``; ``None``: the run file's or ``sim``) and
    ``--model``, each checked by the parser."""
    parser.add_argument(
        "--robot",
        type=robot_spec,
        default=robot,
        help="sim (default), serial:PORT[@BAUD], pioneer:PORT[@BAUD], pioneer:tcp://HOST:PORT "
        "or create2:PORT",
    )
    parser.add_argument(
        "--model",
        type=model_spec,
        default=None,
        help="the robot: labmate (default; p3dx for a Pioneer, create2 for a Create 2), p3dx, "
        "create2 or a TOML file",
    )


def add_run_options(parser: argparse.ArgumentParser, duration: float | None) -> None:
    """The options every experiment runner (and ``run RUN.toml``) shares."""
    parser.add_argument("--seed", type=seed_number, default=None, help="random seed (default 1)")
    parser.add_argument("--realtime", action="store_true", help="run with the wall clock")
    parser.add_argument(
        "--duration",
        type=positive_seconds,
        default=None,
        help="robot seconds" + (f" (default {duration:g})" if duration else ""),
    )
    add_robot_options(parser)
    parser.add_argument("--plot", type=Path, default=None, help="figure path (.png, .pdf, .svg)")
    parser.add_argument(
        "--trace", type=Path, default=None, help="trace path (.jsonl; .mcap: MCAP, for Foxglove)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("out"),
        help="folder for the trace and the figure when --trace and --plot are not given "
        "(default ./out)",
    )
    parser.add_argument("--quiet", action="store_true", help="only the summary")
    parser.add_argument("--no-noise", action="store_true", help="turn sonar noise off")
    parser.add_argument(
        "--live",
        action="store_true",
        help="with --realtime: serve the run to Foxglove on ws://127.0.0.1:PORT",
    )
    parser.add_argument(
        "--live-port",
        type=port_number,
        default=8765,
        help="the --live port (default 8765; 0: any free one)",
    )


def port_number(text: str) -> int:
    """An argparse type: a TCP port, 0 (any free one) to 65535."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"{value}: give a port from 0 to 65535")
    return value


def _parser(experiment: Experiment) -> argparse.ArgumentParser:
    parser = Parser(prog=f"python -m examples.{experiment.name}", description=experiment.title)
    add_run_options(parser, experiment.duration)
    parser.add_argument(
        "--world",
        type=Path,
        default=None,
        help="any world file instead of the experiment's (its own criteria are then skipped)",
    )
    parser.add_argument(
        "--client",
        nargs="+",
        action="append",
        default=[],
        metavar="SPEC",
        help="add a client of one's own: MODULE:CLASS[:PRIORITY] then its parameters as "
        "KEY=VALUE (TOML values: 0.5, true, 'text'); repeatable",
    )
    return parser


def main(experiment: Experiment, argv: Sequence[str] | None = None) -> int:
    """The command line of an experiment; returns the exit status (0: success)."""
    from .runfile import RunFileError, client_from_words, load_world

    parser = _parser(experiment)
    args = parser.parse_args(argv)
    seed = 1 if args.seed is None else args.seed
    robot = args.robot or "sim"
    try:
        model = default_model(robot) if args.model is None else args.model
        description = load_description(model)
        world = load_world(args.world) if args.world is not None else None
        try:  # the clients may need something of the world (a goal) or the robot (sonars)
            experiment_clients(experiment, world or load_world(experiment.world), description)
        except DescriptionError:
            raise
        except ValueError as error:
            raise RunFileError(str(error)) from None
        extra = [client_from_words(words, world, description) for words in args.client]
        inputs = [experiment.world, *([args.world] if args.world else [])]
        trace_path, plot_path = plan_outputs(
            args.trace, args.plot, args.out, f"{experiment.name}-seed{seed}", inputs
        )
    except (WorldError, RunFileError, OutputError, DescriptionError) as error:
        print(f"{parser.prog}: {error}", file=sys.stderr)
        return 2
    return execute(
        experiment,
        trace_path=trace_path,
        plot_path=plot_path,
        seed=seed,
        duration=args.duration,
        robot=robot,
        realtime=args.realtime,
        sonar_noise=not args.no_noise,
        quiet=args.quiet,
        world=world,
        extra=extra,
        model=model,
        live_port=args.live_port if args.live else None,
    )


def _whole(path: Path) -> Trace:
    """The trace written to ``path``, read back whole for the figure (a run that
    writes its trace keeps only what its judgement needs)."""
    try:
        return load_trace(path)
    except TraceError as error:
        if error.trace is None:
            raise
        return error.trace


def execute(
    experiment: Experiment,
    *,
    trace_path: Path,
    plot_path: Path,
    seed: int,
    duration: float | None,
    robot: str,
    realtime: bool,
    sonar_noise: bool,
    quiet: bool,
    world: World | None = None,
    extra: Sequence[tuple[Reactor, int | None]] = (),
    model: str | Path | None = None,
    live_port: int | None = None,
) -> int:
    """Run, print the summary, write the figure; the exit status (0: success, 1:
    not, 2: could not run, 130: interrupted).  The outputs were checked before.
    ``live_port``: serve the run to Foxglove there (``--live``), a real-time run
    only (a serial robot's always is)."""
    if live_port is not None:
        if not realtime and robot == "sim":
            print("--live: only for a run in real time (--realtime)", file=sys.stderr)
            return 2
        why = foxglove_missing()
        if why is not None:
            print(f"--live: the live Foxglove view {why}", file=sys.stderr)
            return 2
    logging.basicConfig(level=logging.ERROR if quiet else logging.WARNING, format="%(message)s")
    if robot != "sim":
        seconds = duration or experiment.duration
        print(
            f"{robot}: a serial robot runs in real time (up to {seconds:g} s); "
            f"the emulator must serve this run's world "
            f"({(world.source if world is not None else experiment.world.name)})",
            file=sys.stderr,
        )
    partial: list[RunResult] = []
    try:
        with sigterm_as_interrupt():
            result = run_sync(
                experiment,
                partial=partial,
                seed=seed,
                duration=duration,
                robot=robot,
                model=model,
                realtime=realtime,
                sonar_noise=sonar_noise,
                quiet=quiet,
                progress=realtime or robot != "sim",
                live=realtime and not quiet,
                world=world,
                extra=extra,
                trace=trace_path,
                foxglove_port=live_port,
            )
    except (RobotError, WorldError, TraceError, RunError, DescriptionError) as error:
        print(f"error: {error}", file=sys.stderr)
        if trace_path.exists():
            print(f"trace (up to the error): {trace_path}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if not partial:
            raise
        result = partial[0]
        print("interrupted: the trace holds what was collected", file=sys.stderr)
    print(summary(result))
    print(f"trace: {result.trace_path}")
    try:
        result.plot_path = plot_trace(_whole(trace_path), plot_path)
        print(f"figure: {result.plot_path}")
    except FiguresUnavailable as error:
        print(f"figure: not drawn ({error})")
    if result.trace.end is not None and result.trace.end.reason == "interrupted":
        return 130
    return 0 if result.success else 1
