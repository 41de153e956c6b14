"""Running an experiment: a world, a set of clients, a robot, and what to show.

An :class:`Experiment` says what to run (its world file, the clients it attaches
to the sensing task, how long, and what success means); :func:`run` runs it on the
simulator or on a serial robot and returns a :class:`RunResult` with the trace in
memory; :func:`main` is the command line every ``examples.experimentN`` shares::

    python -m examples.experiment1 [--seed N] [--realtime] [--duration S]
        [--robot sim | serial:PORT[@BAUD]] [--plot PATH] [--trace PATH] [--quiet]

It prints the client roster, one line per verdict in the paper's style
(``Accepted TURN-LEFT from 1``), then a summary.  Copy an example to make your own.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import importlib.util
import itertools
import logging
import math
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel

from .. import clock
from ..body import to_world, to_world_pose
from ..commands import Outcome, Verdict
from ..frames import Reactor
from ..robot import Pose, Robot, RobotError
from ..sensing import SensorHub
from ..server import Server, ServerRecord, Subscription
from ..sim import SimConfig, SimulatedRobot, World, WorldError
from ..sim.sensors import SonarConfig
from .figures import FiguresUnavailable, plot_trace
from .live import LiveView, open_live_view
from .trace import AnyRecord, ClientEntry, Trace, TraceEnd, TraceHeader, TracingRobot, write_trace

__all__ = ["Experiment", "RunResult", "main", "run", "run_sync"]

logger = logging.getLogger("commanding_sensors.tooling.runner")


@dataclass(frozen=True)
class Experiment:
    """What to run.

    ``clients(world)`` makes the reactors to attach, highest priority first (the
    roster's order).  ``finished(pose, clients)`` may end the run early (the goal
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
    clients: Callable[[World], Sequence[Reactor]]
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

    @property
    def success(self) -> bool:
        return not self.failures

    @property
    def has_truth(self) -> bool:
        """True when the run knows the true pose (the simulator), not only odometry."""
        return bool(self.trace.of_kind("pose"))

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
        return [p.true_pose for p in self.trace.of_kind("pose")]

    @property
    def odometry_path(self) -> list[Pose]:
        """The odometry of every state reading, in the world frame."""
        poses = [s.pose for s in self.trace.of_kind("state")]
        return [Pose(*p) for p in to_world(self.world.start, np.reshape(poses, (-1, 3))).tolist()]

    @property
    def path(self) -> list[Pose]:
        """The true path where it is known (the simulator), else the odometry path."""
        return self.true_path or self.odometry_path

    @property
    def distance(self) -> float:
        path = self.path
        return sum(math.dist(a[:2], b[:2]) for a, b in itertools.pairwise(path))

    def verdict_counts(self) -> dict[str, Counter[str]]:
        counts: dict[str, Counter[str]] = {}
        for verdict in self.trace.verdicts:
            counts.setdefault(verdict.client, Counter())[verdict.outcome.value] += 1
        return counts

    def control_share(self) -> dict[str, float]:
        """The share of the run each client was in control (idle not counted)."""
        spans: dict[str, float] = {}
        current: tuple[str, float] | None = None
        for notice in self.trace.of_kind("notice"):
            if notice.event in ("control", "idle", "stop"):
                if current is not None:
                    spans[current[0]] = spans.get(current[0], 0.0) + notice.time - current[1]
                current = (notice.client, notice.time) if notice.event == "control" else None
        if current is not None:
            spans[current[0]] = spans.get(current[0], 0.0) + self.sim_seconds - current[1]
        total = sum(spans.values()) or 1.0
        return {name: share / total for name, share in spans.items()}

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


def jittered(start: Pose, seed: int, jitter: tuple[float, float]) -> Pose:
    """``start`` moved by up to ``jitter`` (metres, degrees), drawn from ``seed``."""
    rng = np.random.default_rng([seed, 0x5EED])
    dx, dy = rng.uniform(-jitter[0], jitter[0], size=2)
    dh = math.radians(float(rng.uniform(-jitter[1], jitter[1])))
    return Pose(start.x + float(dx), start.y + float(dy), start.heading + dh)


def parse_robot(spec: str) -> tuple[str, str | None, int]:
    """``sim`` or ``serial:PORT[@BAUD]`` -> (kind, port, baud)."""
    if spec == "sim":
        return "sim", None, 0
    if spec.startswith("serial:") and len(spec) > len("serial:"):
        port, _, baud = spec[len("serial:") :].partition("@")
        if baud and not baud.isdigit():
            raise ValueError(f"--robot: baud rate {baud!r} is not a number")
        return "serial", port, int(baud) if baud else 9600
    raise ValueError(f"--robot: {spec!r} is neither 'sim' nor 'serial:PORT[@BAUD]'")


async def run(
    experiment: Experiment,
    *,
    seed: int = 1,
    duration: float | None = None,
    robot: str = "sim",
    realtime: bool = False,
    sonar_noise: bool = True,
    quiet: bool = True,
    progress: bool = False,
    live: bool = False,
    foxglove_port: int | None = None,
    partial: list[RunResult] | None = None,
) -> RunResult:
    """Run ``experiment`` once (inside a running loop of the right time mode).

    If the run is cancelled (Ctrl-C), what it collected so far is appended to
    ``partial`` as a result whose trace ends with reason ``interrupted``, and the
    cancellation goes on.  ``foxglove_port`` serves the run live to Foxglove
    (:mod:`.foxglove_live`; 0: any free port)."""
    world = World.from_toml(experiment.world)
    duration = experiment.duration if duration is None else duration
    kind, port, baud = parse_robot(robot)
    config = SimConfig(sonar=SonarConfig(noise=0.01 if sonar_noise else 0.0))
    sim = SimulatedRobot(world, seed=seed, realtime=realtime, config=config)
    start = world.start
    if kind == "sim" and any(experiment.start_jitter):
        start = jittered(world.start, seed, experiment.start_jitter)
        sim.place(*start)
    low_level: Robot
    if kind == "sim":
        low_level = sim
    else:
        from ..serial import SerialRobot

        assert port is not None
        low_level = SerialRobot(port, baud)
    tracing = TracingRobot(low_level)
    records: list[ServerRecord] = []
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

    def finish(reason: str) -> RunResult:
        return _result(
            experiment, seed, robot, world, start, roster, sim, tracing, records, reason,
            started, started_wall, duration, realtime, sonar_noise,
        )  # fmt: skip

    try:
        async with contextlib.AsyncExitStack() as stack:
            if kind == "sim":
                await stack.enter_async_context(sim)
            else:
                await stack.enter_async_context(low_level)
            # Entered before the server, so it ends after it: the collector's stream
            # closes when the server stops.
            tasks = await stack.enter_async_context(asyncio.TaskGroup())
            server = await stack.enter_async_context(Server(tracing, seed=seed))
            tasks.create_task(_collect(server.subscribe(), records), name="trace-collector")
            hub = await stack.enter_async_context(SensorHub(server))
            reactors = experiment.clients(world)
            for reactor in reactors:
                client = hub.attach(reactor).client
                roster.append(ClientEntry(name=client.name, id=client.id, priority=client.priority))
            view: LiveView | str | None = open_live_view(world) if live else None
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
            if foxglove_port is not None:  # the records so far, then as they come
                from .foxglove_live import FoxgloveLive, LiveViewError, Source

                header = _header(
                    experiment, seed, robot, world, start, roster, duration, realtime, sonar_noise
                )
                try:
                    fox = FoxgloveLive(header, port=foxglove_port)
                except LiveViewError as error:
                    print(f"Foxglove live view off ({error})", file=sys.stderr)
                else:
                    await stack.enter_async_context(fox)
                    print(f"Foxglove live view: {fox.url}", file=sys.stderr)
                    truth = sim.telemetry.records if kind == "sim" else []
                    sources: list[Source] = [
                        (truth, _TRUTH),
                        (tracing.readings, None),
                        (records, None),
                    ]
                    fox_task = tasks.create_task(fox.follow(sources), name="foxglove-live")
                    stack.callback(fox_task.cancel)
            deadline = started + duration
            next_progress = started + 5.0
            while loop.time() < deadline:
                await asyncio.sleep(min(0.25, deadline - loop.time()))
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
        if partial is not None:
            partial.append(finish("interrupted"))
        raise
    finally:
        if echo is not None:
            server_log.removeHandler(echo)
            server_log.propagate = True
    return finish(reason)


def _result(
    experiment: Experiment,
    seed: int,
    robot: str,
    world: World,
    start: Pose,
    roster: list[ClientEntry],
    sim: SimulatedRobot,
    tracing: TracingRobot,
    records: list[ServerRecord],
    reason: str,
    started: float,
    started_wall: float,
    duration: float,
    realtime: bool,
    sonar_noise: bool,
) -> RunResult:
    """The run's result, its trace in memory, ending with ``reason``."""
    loop = asyncio.get_running_loop()
    kind = "sim" if robot == "sim" else "serial"
    sim_seconds = loop.time() - started
    header = _header(experiment, seed, robot, world, start, roster, duration, realtime, sonar_noise)
    truth: list[AnyRecord] = (
        [r for r in sim.telemetry.records if r.kind in _TRUTH] if kind == "sim" else []
    )
    everything: list[AnyRecord] = [*truth, *tracing.readings, *records]
    everything.sort(key=_time_of)
    result = RunResult(
        experiment=experiment,
        seed=seed,
        world=world,
        trace=Trace(header, everything, end=TraceEnd(time=loop.time(), reason=reason)),
        sim_seconds=sim_seconds,
        wall_seconds=time.perf_counter() - started_wall,
    )
    result.failures = experiment.check(result)
    return result


_TRUTH = ("pose", "collision", "placed")
"""The simulator's telemetry a trace keeps: what only the simulator knows."""


def _header(
    experiment: Experiment,
    seed: int,
    robot: str,
    world: World,
    start: Pose,
    roster: list[ClientEntry],
    duration: float,
    realtime: bool,
    sonar_noise: bool,
) -> TraceHeader:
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
        },
    )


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


def _parser(experiment: Experiment) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=f"python -m examples.{experiment.name}", description=experiment.title
    )
    parser.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    parser.add_argument("--realtime", action="store_true", help="run with the wall clock")
    parser.add_argument(
        "--duration",
        type=positive_seconds,
        default=None,
        help=f"robot seconds (default {experiment.duration:g})",
    )
    parser.add_argument("--robot", default="sim", help="sim (default) or serial:PORT[@BAUD]")
    parser.add_argument("--plot", type=Path, default=None, help="figure path (PNG)")
    parser.add_argument(
        "--trace", type=Path, default=None, help="trace path (JSON lines; MCAP if it ends in .mcap)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("out"),
        help="folder for the default trace and figure (default ./out)",
    )
    parser.add_argument("--quiet", action="store_true", help="only the summary")
    parser.add_argument(
        "--live",
        action="store_true",
        help="with --realtime: serve the run to Foxglove on ws://127.0.0.1:PORT",
    )
    parser.add_argument(
        "--live-port", type=int, default=8765, help="the --live port (default 8765; 0: any)"
    )
    parser.add_argument("--no-noise", action="store_true", help="turn sonar noise off")
    return parser


def main(experiment: Experiment, argv: Sequence[str] | None = None) -> int:
    """The command line of an experiment; returns the exit status (0: success)."""
    args = _parser(experiment).parse_args(argv)
    logging.basicConfig(
        level=logging.ERROR if args.quiet else logging.WARNING, format="%(message)s"
    )
    try:
        parse_robot(args.robot)
    except ValueError as error:
        print(error, file=sys.stderr)
        return 2
    if args.live and not args.realtime and args.robot == "sim":
        print("--live: only for a run in real time (--realtime)", file=sys.stderr)
        return 2
    foxglove = args.live or (args.trace is not None and args.trace.suffix == ".mcap")
    if foxglove and not all(importlib.util.find_spec(m) for m in ("foxglove", "mcap")):
        extra = 'pip install -e ".[foxglove]"'
        print(f"MCAP traces and --live need the foxglove extra: {extra}", file=sys.stderr)
        return 2
    if args.robot != "sim":
        seconds = args.duration or experiment.duration
        print(
            f"{args.robot}: a serial robot runs in real time (up to {seconds:g} s); "
            f"the emulator must serve this experiment's world ({experiment.world.name})",
            file=sys.stderr,
        )
    partial: list[RunResult] = []
    try:
        result = run_sync(
            experiment,
            partial=partial,
            seed=args.seed,
            duration=args.duration,
            robot=args.robot,
            realtime=args.realtime,
            sonar_noise=not args.no_noise,
            quiet=args.quiet,
            progress=args.realtime or args.robot != "sim",
            live=args.realtime and not args.quiet,
            foxglove_port=args.live_port if args.live else None,
        )
    except (RobotError, WorldError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if not partial:
            raise
        result = partial[0]
        print("interrupted: writing what was collected", file=sys.stderr)
    trace_path = args.trace or args.out / f"{experiment.name}-seed{args.seed}.jsonl"
    trace = result.trace
    write = write_trace
    if trace_path.suffix == ".mcap":
        from .mcap_trace import write_mcap_trace as write
    result.trace_path = write(trace_path, trace.header, trace.records, end=trace.end)
    plot_path = args.plot or trace_path.with_suffix(".png")
    print(summary(result))
    print(f"trace: {result.trace_path}")
    try:
        result.plot_path = plot_trace(result.trace, plot_path)
        print(f"figure: {result.plot_path}")
    except FiguresUnavailable as error:
        print(f"figure: not drawn ({error})")
    if result.trace.end is not None and result.trace.end.reason == "interrupted":
        return 130
    return 0 if result.success else 1
