"""``python -m commanding_sensors serve`` and ``watch``: a server with its robot on
Zenoh, and a live view of one.

::

    python -m commanding_sensors serve --experiment experiment1 [--remote-only]
        [--wait-for N] [--fast] [--listen tcp/127.0.0.1:7447] [--any-interface]
        [--prefix P] [--lease S] [--zenoh-config FILE] [--robot sim|serial:PORT]
        [--default-hold S] [--trace PATH] [--live [--live-port PORT]]
    python -m commanding_sensors serve --world FILE     # a world, no clients of its own
    python -m commanding_sensors watch [PREFIX] [--connect ENDPOINT]

``serve`` runs an experiment as the runner does (its world, robot and clients,
:mod:`commanding_sensors.tooling.runner`'s helpers), with a
:class:`~commanding_sensors.remote.ServeBridge` beside it, and prints where it
listens and the summary at the end.  ``--fast`` runs it on virtual time in
lockstep with its remote reactors.  ``--live`` serves the run to Foxglove as it
happens (not with ``--fast``), fed by the runner's
:class:`~commanding_sensors.tooling.runner.TraceStream` as a run's is.  Zenoh (the
``remote`` extra) is imported only when one of these commands runs.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import importlib
import logging
import math
import sys
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import TYPE_CHECKING

from .. import clock
from ..description import DescriptionError, load_description
from ..robot import RobotError
from ..sensing import SensorHub
from ..server import Server, ServerRecord
from ..sim import SimulatedRobot, World, WorldError
from . import runner
from .trace import (
    ClientEntry,
    Trace,
    TraceEnd,
    TraceHeader,
    TracingRobot,
    foxglove_missing,
    write_trace,
)

if TYPE_CHECKING:
    from ..remote import ServeBridge, ZenohSettings

__all__ = ["add_commands", "serve_experiment"]

logger = logging.getLogger("commanding_sensors.tooling.serve")

OnReady = Callable[["ServeBridge"], Awaitable[None]]


def load_experiment(name: str) -> runner.Experiment:
    """``experiment1`` (one of ``examples/``) or a module path with an ``EXPERIMENT``."""
    module = importlib.import_module(name if "." in name else f"commanding_sensors.examples.{name}")
    experiment = getattr(module, "EXPERIMENT", None)
    if not isinstance(experiment, runner.Experiment):
        raise ValueError(f"--experiment: {name!r} defines no EXPERIMENT")
    return experiment


def world_experiment(path: Path) -> runner.Experiment:
    """A world and no clients of its own: for remote clients alone, until stopped."""
    return runner.Experiment(
        name=path.stem, title=f"{path.name}, remote clients only", world=path,
        clients=lambda world: [], duration=math.inf, start_jitter=(0.0, 0.0),
    )  # fmt: skip


async def serve_experiment(
    experiment: runner.Experiment,
    settings: ZenohSettings,
    *,
    seed: int = 1,
    duration: float | None = None,
    robot: str = "sim",
    prefix: str | None = None,
    local_clients: bool = True,
    trace: bool = True,
    on_ready: OnReady | None = None,
    react_timeout: float = 0.05,
    default_hold: float = 0.0,
    model: str | Path | None = None,
    live_port: int | None = None,
) -> runner.RunResult | None:
    """Run ``experiment`` with its server on Zenoh; its result (``None`` if not
    ``trace``: a long serve keeps no records).  ``on_ready(bridge)`` is awaited
    once the bridge listens, before the robot's clock starts (to wait for remote
    clients).  On a virtual-time loop the run is in lockstep with its remote
    reactors (see :mod:`commanding_sensors.remote.bridge`).  ``default_hold``: the
    server's control hold (s) for every client, local or remote, connected without
    one (0: the paper's rule).  ``robot`` and ``model`` as the runner takes them.
    ``live_port``: serve the run to Foxglove there as it goes (0: any free port;
    its records then pass through a :class:`~.runner.TraceStream` as the run goes,
    which keeps nothing unless ``trace``)."""
    from ..remote import ServeBridge

    world = World.from_toml(experiment.world)
    duration = experiment.duration if duration is None else duration
    kind = runner.parse_robot(robot)[0]
    model = runner.default_model(robot) if model is None else model
    description = load_description(model)
    realtime = not clock.is_virtual()
    sim = SimulatedRobot(world, seed=seed, realtime=realtime, description=description)
    start = world.start
    if kind == "sim" and any(experiment.start_jitter):
        start = runner.jittered(world.start, seed, experiment.start_jitter)
        sim.place(*start)
    low_level = runner.open_robot(robot, sim, description)
    tracing = TracingRobot(low_level) if trace or live_port is not None else None
    records: list[ServerRecord] = []
    loop = asyncio.get_running_loop()
    roster: list[ClientEntry] = []
    reason = "duration"
    stream = None
    if tracing is not None:  # keep=None: every record; else nothing (a live view alone)
        stream = runner.TraceStream(
            sim.telemetry if kind == "sim" else None,
            tracing,
            records,
            keep=None if trace else frozenset(),
            path="pose" if trace else "",
        )

    def header() -> TraceHeader:
        return TraceHeader(
            experiment=experiment.name,
            seed=seed,
            robot=robot,
            world=world.spec,
            clients=tuple(roster),
            config={"duration": duration, "realtime": realtime, "sonar_noise": True,
                    "start": list(start), "model": str(model)},
        )  # fmt: skip

    try:
        async with contextlib.AsyncExitStack() as stack:
            await stack.enter_async_context(low_level)
            tasks = await stack.enter_async_context(asyncio.TaskGroup())
            server = await stack.enter_async_context(
                Server(tracing or low_level, seed=seed, default_hold=default_hold)
            )
            if tracing is not None:
                tasks.create_task(
                    runner._collect(server.subscribe(), records), name="trace-collector"
                )
            bridge = await stack.enter_async_context(
                ServeBridge(
                    server,
                    prefix=prefix,
                    settings=settings,
                    robot_name="sim" if kind == "sim" else kind,
                    react_timeout=react_timeout,
                )
            )
            if on_ready is not None:
                await on_ready(bridge)
            started_wall, started = time.perf_counter(), loop.time()
            hub = await stack.enter_async_context(SensorHub(server))
            bridge.serve_frames(hub)
            reactors = []
            if local_clients:
                reactors = list(runner.experiment_clients(experiment, world, description))
            for reactor in reactors:
                hub.attach(reactor)
            roster = [
                ClientEntry(name=c.name, id=c.id, priority=c.priority)
                for c in sorted(server.clients, key=lambda c: c.id)
            ]
            if stream is not None and live_port is not None:
                _open_live(stream, header(), live_port)
            deadline = started + duration
            while loop.time() < deadline:
                await asyncio.sleep(min(0.25, deadline - loop.time()))
                if stream is not None:
                    stream.tick(loop.time())
                if bridge.lost:
                    reason = "the server lost its Zenoh session"
                    break
                if experiment.finished is not None:
                    pose = sim.true_pose if kind == "sim" else runner._odometry(server)
                    if experiment.finished(pose, reactors):
                        reason = "finished"
                        break
    except BaseException:
        if stream is not None:
            stream.close(TraceEnd(time=loop.time(), reason="error"))
        raise
    if stream is None:
        return None
    stream.drain()  # every record, in time order
    end = TraceEnd(time=loop.time(), reason=reason)
    stream.close(end)
    if not trace:
        return None
    result = runner.RunResult(
        experiment=experiment,
        seed=seed,
        world=world,
        trace=Trace(header(), stream.kept, end=end),
        sim_seconds=loop.time() - started,
        wall_seconds=time.perf_counter() - started_wall,
    )
    result.failures = experiment.check(result)
    return result


def _open_live(stream: runner.TraceStream, header: TraceHeader, port: int) -> None:
    """Serve the run to Foxglove: one more viewer the stream feeds (a port that
    cannot be served leaves the run going without it, said on standard error)."""
    from .foxglove_live import FoxgloveLive, LiveViewError

    try:
        live = FoxgloveLive(header, port=port)
    except LiveViewError as error:
        print(f"Foxglove live view off ({error})", file=sys.stderr)
        return
    stream.viewers.append(live)
    print(f"Foxglove live view: {live.url}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------- command line


DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"  # remote.DEFAULT_ENDPOINT (not imported: no Zenoh here)


def _zenoh_options(parser: argparse.ArgumentParser, *, listen: bool) -> None:
    if listen:
        parser.add_argument(
            "--listen",
            action="append",
            default=None,
            metavar="ENDPOINT",
            help=f"Zenoh endpoint to listen on (repeatable; default {DEFAULT_ENDPOINT})",
        )
        parser.add_argument(
            "--any-interface",
            action="store_true",
            help="allow listening off the loopback interface (a shared network: add TLS)",
        )
    else:
        parser.add_argument(
            "--connect",
            action="append",
            default=None,
            metavar="ENDPOINT",
            help=f"Zenoh endpoint of the server (repeatable; default {DEFAULT_ENDPOINT})",
        )
    parser.add_argument(
        "--lease", type=runner.positive_seconds, default=1.0, help="Zenoh lease, s (default 1)"
    )
    parser.add_argument(
        "--zenoh-config", type=Path, default=None, help="a Zenoh JSON5 config (TLS, auth)"
    )


def add_commands(commands: argparse._SubParsersAction[runner.Parser]) -> None:
    """Add ``serve`` and ``watch`` to the package's command line."""
    sv = commands.add_parser("serve", help="run a server with its robot on Zenoh")
    what = sv.add_mutually_exclusive_group(required=True)
    what.add_argument("--experiment", help="an experiment of examples/ (experiment1, ...)")
    what.add_argument("--world", type=Path, help="a world file: remote clients only")
    runner.add_robot_options(sv, robot="sim")
    sv.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    sv.add_argument("--duration", type=runner.positive_seconds, default=None, help="robot s")
    sv.add_argument("--prefix", default=None, help="key prefix (default commanding_sensors/sim)")
    sv.add_argument("--remote-only", action="store_true", help="no local clients")
    sv.add_argument(
        "--wait-for", type=int, default=0, metavar="N", help="start once N remote clients are in"
    )
    sv.add_argument(
        "--fast", action="store_true", help="virtual time, in lockstep with remote reactors"
    )
    sv.add_argument(
        "--trace",
        type=Path,
        default=None,
        help="write the run's trace here (.jsonl; .mcap: MCAP, for Foxglove)",
    )
    sv.add_argument(
        "--live", action="store_true", help="serve the run to Foxglove (not with --fast)"
    )
    sv.add_argument(
        "--live-port",
        type=runner.port_number,
        default=8765,
        help="the --live port (default 8765; 0: any free one)",
    )
    sv.add_argument(
        "--default-hold",
        type=runner.positive_seconds,
        default=0.0,
        metavar="S",
        help="control hold of clients connected without one (default 0: the paper's rule)",
    )
    _zenoh_options(sv, listen=True)
    sv.set_defaults(handler=serve_main)
    wt = commands.add_parser("watch", help="a live view of a server on Zenoh")
    wt.add_argument("prefix", nargs="?", default="commanding_sensors/sim", help="key prefix")
    wt.add_argument("--count", type=int, default=None, help="screens to draw, then exit")
    wt.add_argument("--interval", type=runner.positive_seconds, default=0.5, help="s per screen")
    _zenoh_options(wt, listen=False)
    wt.set_defaults(handler=watch_main)


def _settings(args: argparse.Namespace, *, listen: bool) -> ZenohSettings:
    from ..remote import ZenohSettings

    endpoints = tuple((args.listen if listen else args.connect) or [DEFAULT_ENDPOINT])
    return ZenohSettings(
        listen=endpoints if listen else (),
        connect=() if listen else endpoints,
        lease=args.lease,
        any_interface=getattr(args, "any_interface", False),
        config_file=args.zenoh_config,
    )


def serve_main(args: argparse.Namespace) -> int:
    """``serve``: exit status 0 (success or stopped), 1 (the experiment failed), 2 (bad setup)."""
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    try:
        from ..remote import RemoteError

        settings = _settings(args, listen=True)
        experiment = (
            load_experiment(args.experiment) if args.experiment else world_experiment(args.world)
        )
        runner.parse_robot(args.robot)
        if args.trace is not None:
            runner.trace_path_checked(args.trace)
        if args.live:
            if args.fast and args.robot == "sim":
                raise ValueError("--live: only for a run in real time (not with --fast)")
            why = foxglove_missing()
            if why is not None:
                raise ValueError(f"--live: the live Foxglove view {why}")
    except ImportError as error:
        print(f"error: {error} (install the remote extra: pip install "
              "'commanding-sensors[remote]')", file=sys.stderr)  # fmt: skip
        return 2
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2

    async def ready(bridge: ServeBridge) -> None:
        print(
            f"serving {bridge.keys.prefix} on Zenoh at {', '.join(bridge.endpoints)} "
            f"(lease {settings.lease:g} s)\nremote clients: RemoteServer({bridge.keys.prefix!r}, "
            f"settings=ZenohSettings(connect=({bridge.endpoints[0]!r},)))\n"
            f"watch: python -m commanding_sensors watch {bridge.keys.prefix} "
            f"--connect {bridge.endpoints[0]}",
            flush=True,
        )
        if args.wait_for:
            print(f"waiting for {args.wait_for} remote clients ...", flush=True)
            await bridge.wait_for_clients(args.wait_for)

    realtime = not args.fast or args.robot != "sim"
    try:
        result = clock.run(
            serve_experiment(
                experiment,
                settings,
                seed=args.seed,
                duration=args.duration,
                robot=args.robot,
                prefix=args.prefix,
                local_clients=not args.remote_only,
                trace=args.world is None,
                on_ready=ready,
                default_hold=args.default_hold,
                model=args.model,
                live_port=args.live_port if args.live else None,
            ),
            realtime=realtime,
        )
    except (RemoteError, RobotError, WorldError, DescriptionError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("stopped", file=sys.stderr)
        return 0
    if result is None:
        return 0
    print(runner.summary(result))
    if args.trace is not None:
        trace = result.trace
        print(f"trace: {write_trace(args.trace, trace.header, trace.records, end=trace.end)}")
    return 0 if result.success else 1


def watch_main(args: argparse.Namespace) -> int:
    """``watch``: a live terminal view until Ctrl-C (or ``--count`` screens)."""
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    try:
        from ..remote import RemoteError, RemoteServer
        from ..remote.watch import watch

        settings = _settings(args, listen=False)
    except ImportError as error:
        print(f"error: {error} (install the remote extra)", file=sys.stderr)
        return 2
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2

    async def main() -> None:
        async with RemoteServer(args.prefix, settings=settings) as remote:
            await watch(remote, count=args.count, interval=args.interval)

    try:
        asyncio.run(main())
    except RemoteError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    return 0
