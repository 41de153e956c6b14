"""A supervisor switching clients and priorities at run time, on the simulator.

The paper's conclusion points at higher-level controllers that select clients and
change their priorities to realise a behaviour.  Here a supervisor runs three
phases in the experiment-3 hallway (two open doors):

1. ``cruise``: collision avoidance (1) and the navigator (9) until 3 m travelled;
2. ``find a door``: the door finder joins at priority 5, and the navigator is
   demoted to 10, until the robot has gone through a door;
3. ``halt``: the door finder and the navigator leave, a halt client (2) stops the
   robot.

It prints every verdict in the paper's style (``Accepted GO-FRWD from 2``) and
each phase change.

    python -m examples.supervisor [--seed N] [--realtime] [--quiet]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import sys
from collections.abc import Callable
from pathlib import Path

from commanding_sensors import Server, SimulatedRobot, World, clock
from commanding_sensors.clients import (
    CollisionAvoidance,
    DoorFinder,
    Halt,
    Navigator,
    Phase,
    Supervisor,
)
from commanding_sensors.frames import Frame, Reactor, Status
from commanding_sensors.sensing import SensorHub
from commanding_sensors.sensors import ReactionConfig
from commanding_sensors.server import Subscription
from commanding_sensors.tooling.runner import Parser, positive_seconds, seed_number

WORLD = Path(__file__).parent / "worlds" / "two_doors.toml"


def travelled(metres: float) -> Callable[[Frame], bool]:
    def until(frame: Frame) -> bool:
        return frame.state is not None and frame.state.pose.x > metres

    return until


async def show(stream: Subscription, quiet: bool) -> None:
    async for record in stream:
        if record.kind == "verdict" and not quiet:
            print(record.log_line())
        elif record.kind == "notice" and record.event == "control" and not quiet:
            print(f"Control: {record.detail} ({record.client})")
        elif record.kind == "notice" and record.event == "idle" and not quiet:
            print(f"Idle: {record.detail}" if record.detail else "Idle")
        elif record.kind == "notice" and record.event == "connect":
            print(f"{record.client}: {record.detail.split(',')[0]}")
        elif record.kind == "notice" and record.event in ("disconnect", "priority"):
            what = "leaves" if record.event == "disconnect" else f"priority {record.detail}"
            print(f"{record.client}: {what}")


async def main(seed: int, realtime: bool, quiet: bool, duration: float) -> int:
    world = World.from_toml(WORLD)
    robot = SimulatedRobot(world, seed=seed, realtime=realtime)
    finder = DoorFinder()
    registry: dict[str, Reactor] = {
        "Collision Avoidance": CollisionAvoidance(sensors=ReactionConfig.for_corridor(2.4)),
        "Simple Navigation": Navigator(),
        "Door Finder": finder,
        "Halt": Halt(),
    }
    phases = [
        Phase("cruise", {"Collision Avoidance": 1, "Simple Navigation": 9}, travelled(3.0)),
        Phase(
            "find a door",
            {"Collision Avoidance": 1, "Door Finder": 5, "Simple Navigation": 10},
            lambda frame: finder.status is Status.SUCCEEDED,
        ),
        Phase("halt", {"Collision Avoidance": 1, "Halt": 2}),
    ]
    async with Server(robot) as server, asyncio.TaskGroup() as tasks:
        stream = server.subscribe()
        tasks.create_task(show(stream, quiet))  # ends when the stream is closed
        print("Server starts as process 0")
        async with SensorHub(server) as hub:
            loop = asyncio.get_running_loop()
            halted = asyncio.Event()

            def announce(phase: Phase) -> None:
                print(f"-- {loop.time():7.2f} s  Supervisor: phase {phase.name!r}")
                if phase is phases[-1]:
                    halted.set()

            supervisor = Supervisor(hub, registry, phases, on_phase=announce)
            hub.attach(supervisor)
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(duration):
                    await halted.wait()
            await asyncio.sleep(2.0)  # the halt client stops the robot
        stream.close()
    pose = robot.true_pose
    passed = finder.status is Status.SUCCEEDED
    hits = len(robot.telemetry.of_kind("collision"))
    print(
        f"phases: {', '.join(f'{name} at {t:.1f} s' for t, name in supervisor.history)}; "
        f"door: {finder.target.side if finder.target else 'none'}; passed: {passed}; "
        f"collisions: {hits}; robot at ({pose.x:.2f}, {pose.y:.2f})"
    )
    return 0 if passed and hits == 0 else 1


def cli(argv: list[str] | None = None) -> int:
    parser = Parser(
        prog="python -m examples.supervisor",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--seed", type=seed_number, default=1, help="random seed (default 1)")
    parser.add_argument("--realtime", action="store_true", help="run with the wall clock")
    parser.add_argument("--quiet", action="store_true", help="phases and clients only")
    parser.add_argument(
        "--duration", type=positive_seconds, default=120.0, help="robot seconds at most (120)"
    )
    args = parser.parse_args(argv)
    return clock.run(
        main(args.seed, args.realtime, args.quiet, args.duration), realtime=args.realtime
    )


if __name__ == "__main__":
    sys.exit(cli())
