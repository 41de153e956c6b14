"""``python -m commanding_sensors.emulator``: a robot behind the serial protocol on a
new pseudo-terminal (or a given port); prints the port's path on the first line of
its output and, on stderr, what it serves.

The serial layer (:mod:`commanding_sensors.serial.emulator`) serves any
:class:`~commanding_sensors.robot.Robot`; this command line, with the other
entry points of the experiment tooling, picks the robot: the simulator in a world
file (``--world``) or in an experiment's world (``--experiment``, from
``examples/worlds`` of the checkout holding this package, else of the current
directory), or a recording robot (``--robot recording``); ``--model`` is the
simulated robot's description (``labmate``, ``p3dx`` or a TOML file).  ``--seed`` is the
emulator's own: an experiment's ``--seed`` does not reach it.  Each new session (a
new driver's ``HELLO``) puts the simulated robot back at its world's start, at
rest, odometry zeroed (:func:`~commanding_sensors.serial.emulator.back_to_start`),
unless ``--keep-pose``: a convenience of the simulator's; a real robot stays where
it is.  See ``docs/protocol.md``, "Running an experiment over the emulator"::

    python -m commanding_sensors.emulator --experiment experiment2   # prints PORT
    python -m examples.experiment2 --robot serial:PORT               # real time

``--model p3dx`` simulates a Pioneer 3-DX and serves it over ARCOS, its firmware's
protocol (:mod:`commanding_sensors.pioneer.emulator`), on a new pty or, with
``--tcp HOST:PORT``, on TCP as MobileSim does (``docs/pioneer.md``)::

    python -m commanding_sensors.emulator --model p3dx --tcp 127.0.0.1:8101
    python -m examples.experiment1 --model p3dx --robot pioneer:tcp://127.0.0.1:8101

``--model create2`` serves a simulated iRobot Create 2 over its Open Interface
instead (:mod:`commanding_sensors.create2.emulator`), for ``--robot create2:PORT``.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import signal
import sys
from collections.abc import Callable
from contextlib import AbstractAsyncContextManager
from dataclasses import dataclass
from pathlib import Path

from ..create2.emulator import HazardSource, serve_create2
from ..create2.emulator import Served as Create2Served
from ..create2.oi import Hazards
from ..description import RobotDescription, load_description
from ..pioneer.emulator import DEFAULT_PORT
from ..pioneer.emulator import serve as serve_arcos
from ..robot import Robot
from ..serial.emulator import OnSession, Served, back_to_start, serve
from ..sim import SimulatedRobot, Telemetry, World
from ..sim.sensors import cliffs_seen, wheels_dropped
from ..testing import RecordingRobot
from .runner import world_identity

__all__ = ["ROBOTS", "Serving", "experiment_world", "main", "parse_args", "serial_server"]

log = logging.getLogger(__name__)

CHECKOUT = Path(__file__).resolve().parents[2]
"""The checkout that holds the ``commanding_sensors`` package (its ``examples``):
the experiments are the checkout's, not the library's."""
WORLDS = Path("examples") / "worlds"
EXPERIMENT_WORLDS = {
    "experiment1": "hallway.toml",
    "experiment2": "wall_between.toml",
    "experiment3": "two_doors.toml",
}
"""The world file each ``examples.experimentN`` runs in."""
DEFAULT_EXPERIMENT = "experiment1"


def experiment_world(experiment: str) -> Path:
    """The world file of ``examples.<experiment>``: in the checkout that holds this
    package, else in the current directory (and if in neither, that relative path,
    for the error to name)."""
    name = EXPERIMENT_WORLDS[experiment]
    for base in (CHECKOUT, Path.cwd()):
        if (base / WORLDS / name).is_file():
            return base / WORLDS / name
    return WORLDS / name


@dataclass
class Serving:
    """What a ``--robot`` factory makes: the robot, the hook awaited on each new
    session (see :class:`Emulator`), and what is served, in words."""

    robot: Robot
    on_session: OnSession | None = None
    about: str = ""
    world: tuple[str, bytes] | None = None
    """the served world's name and digest, announced at ``HELLO``"""
    hazards: HazardSource | None = None
    """A simulated Create 2's cliff sensors and wheel drops, for ``--model create2``."""
    description: RobotDescription | None = None
    """The simulated robot's: its sensors are what ``WELCOME`` announces."""


def _simulator(args: argparse.Namespace) -> Serving:
    path = Path(args.world) if args.world else experiment_world(args.experiment)
    world = World.from_toml(path)
    # A long-lived robot: keep only the newest records (bounded memory).
    description = load_description(args.model)
    robot = SimulatedRobot(
        world,
        seed=args.seed,
        realtime=True,
        telemetry=Telemetry(limit=1000),
        description=description,
    )
    # ARCOS and the OI have no session ids to tell a host coming back from a new
    # one: there the robot always stays where the last session left it, as a real
    # one does.
    on_session = (
        None if args.keep_pose or _protocol(args) != "labmate" else back_to_start(robot)
    )
    hazards = create2_hazards(robot) if _protocol(args) == "oi" else None
    x, y, heading = world.start
    sessions = (
        "each session goes on where the last one left the robot"
        if on_session is None
        else "each new session starts there"
    )
    about = (
        f"the simulated {description.name} in {path} (start x={x:g} m, y={y:g} m, heading "
        f"{math.degrees(heading):g}°; seed {args.seed}; {sessions})"
    )
    return Serving(robot, on_session, about, world_identity(world), hazards, description)


def create2_hazards(robot: SimulatedRobot) -> HazardSource:
    """The simulated Create 2's cliff sensors and wheel drops over its world's
    drop-offs, for the OI emulator."""
    description = robot.description

    def hazards() -> Hazards:
        pose = robot.true_pose
        c = (*cliffs_seen(robot.world, description, pose), False, False, False, False)
        drops = wheels_dropped(robot.world, description, pose)
        return Hazards(cliffs=(c[0], c[1], c[2], c[3]), wheel_drops=(drops[0], drops[1]))

    return hazards


def _recording(args: argparse.Namespace) -> Serving:
    return Serving(RecordingRobot(keep=False), None, "a recording robot (no world)")


ROBOTS: dict[str, Callable[[argparse.Namespace], Serving]] = {
    "sim": _simulator,
    "recording": _recording,
}
"""Robot factories by ``--robot`` name; add one to serve another robot."""

EPILOG = """\
Running an experiment over the serial link:
  python -m commanding_sensors.emulator --experiment experiment2   # prints PORT
  python -m examples.experiment2 --robot serial:PORT               # in real time
"""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m commanding_sensors.emulator",
        description=(
            "Serve a robot behind the serial protocol; print the port's path "
            "(the first line of the output) and, on stderr, what is served."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--port", help="serve on this pyserial URL (default: a new pty)")
    parser.add_argument(
        "--protocol",
        choices=("labmate", "arcos", "oi"),
        default=None,
        help="the wire protocol (default: arcos for --model p3dx, oi for --model create2, "
        "else labmate)",
    )
    parser.add_argument(
        "--tcp",
        metavar="HOST:PORT",
        help=f"ARCOS only: serve on TCP (port {DEFAULT_PORT} if left out) instead of a new pty",
    )
    parser.add_argument(
        "--baudrate", type=int, default=None, help="default 9600; 115200 for the Create 2's OI"
    )
    parser.add_argument("--robot", choices=sorted(ROBOTS), default="sim")
    parser.add_argument(
        "--model",
        default="labmate",
        help="the simulated robot: labmate (default), p3dx, create2 (served over the "
        "iRobot Open Interface, for --robot create2:PORT) or a TOML file",
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--experiment",
        choices=sorted(EXPERIMENT_WORLDS),
        default=DEFAULT_EXPERIMENT,
        help=(
            "serve the world of examples.EXPERIMENT (default: %(default)s, "
            "examples/worlds/hallway.toml), from the checkout holding this package "
            "or else the current directory"
        ),
    )
    where.add_argument("--world", help="serve this world file instead")
    parser.add_argument(
        "--seed",
        type=int,
        default=1,
        help=(
            "the simulator's random seed (default 1); the emulator's own: an "
            "experiment's --seed does not reach it over the wire"
        ),
    )
    parser.add_argument(
        "--keep-pose",
        action="store_true",
        help=(
            "a simulator's convenience, off by default: each new session (a new "
            "driver's HELLO) puts the simulated robot back at its world's start, at "
            "rest, odometry zeroed; with --keep-pose it stays where the last session "
            "left it, as a real robot does"
        ),
    )
    parser.add_argument(
        "--watchdog", type=float, default=2.0, help="stop after this silence (s); 0: never"
    )
    parser.add_argument("--log-level", default="WARNING")
    return parser.parse_args(argv)


def _one_line(error: BaseException) -> str:
    return "; ".join(line.strip() for line in str(error).splitlines() if line.strip())


def _protocol(args: argparse.Namespace) -> str:
    """The wire protocol served: asked for, or the one the model's robot speaks."""
    implied = {"p3dx": "arcos", "create2": "oi"}.get(args.model, "labmate")
    return str(args.protocol or implied)


def _tcp(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":") if ":" in text else (text, "", "")
    if port and not port.isdigit():
        raise ValueError(f"--tcp {text!r}: the port is not a number")
    return host or "127.0.0.1", int(port) if port else DEFAULT_PORT


async def _main_arcos(args: argparse.Namespace, serving: Serving) -> int:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    if args.port:
        print("error: --port: ARCOS is served on a new pty or on --tcp", file=sys.stderr)
        return 2
    try:
        tcp = _tcp(args.tcp) if args.tcp else None
        server = serve_arcos(serving.robot, tcp, watchdog=args.watchdog or None)
        async with server as served:
            print(f"emulator: serving {serving.about} over ARCOS", file=sys.stderr, flush=True)
            print(served.path, flush=True)
            await stop.wait()
            log.info("emulator: %s", served.emulator.stats)
    except (OSError, ValueError) as error:
        print(f"error: {args.tcp or 'a new pty'}: {_one_line(error)}", file=sys.stderr)
        return 2
    return 0


def serial_server(
    args: argparse.Namespace, serving: Serving
) -> AbstractAsyncContextManager[Served | Create2Served]:
    """What serves ``serving`` over a serial port for ``args``: the Open Interface
    (no sessions, no watchdog) or the LABMATE's protocol."""
    if _protocol(args) == "oi":
        return serve_create2(
            serving.robot, args.port, baudrate=args.baudrate or 115200, hazards=serving.hazards
        )
    return serve(
        serving.robot,
        args.port,
        baudrate=args.baudrate or 9600,
        watchdog=args.watchdog or None,
        on_session=serving.on_session,
        world=serving.world,
        description=serving.description,
    )


async def _main(args: argparse.Namespace, serving: Serving) -> int:
    if _protocol(args) == "arcos":
        return await _main_arcos(args, serving)
    if args.tcp:
        print("error: --tcp: for ARCOS only (--model p3dx or --protocol arcos)", file=sys.stderr)
        return 2
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        server = serial_server(args, serving)
        async with server as served:
            print(f"emulator: serving {serving.about}", file=sys.stderr, flush=True)
            print(served.path, flush=True)
            await stop.wait()
            log.info("emulator: %s", served.emulator.stats)
    except (OSError, ValueError) as error:  # the port cannot be opened
        print(f"error: {args.port or 'a new pty'}: {_one_line(error)}", file=sys.stderr)
        return 2
    return 0


def main(argv: list[str] | None = None) -> None:
    """The command line; exits with status 2 and a one-line ``error: ...`` on stderr
    when the world or the port is no good."""
    args = parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr)
    try:
        serving = ROBOTS[args.robot](args)
    except (OSError, ValueError) as error:  # WorldError is a ValueError
        print(f"error: {_one_line(error)}", file=sys.stderr)
        sys.exit(2)
    except RecursionError:
        print(f"error: {args.world}: not valid TOML: nested too deeply", file=sys.stderr)
        sys.exit(2)
    status = asyncio.run(_main(args, serving))
    if status:
        sys.exit(status)
