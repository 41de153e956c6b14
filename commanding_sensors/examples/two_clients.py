"""Two clients compete for the simulated LABMATE: ``python -m examples.two_clients``.

A navigator (priority 9) keeps commanding GO-FRWD; a wall watcher (priority 1)
reads the front sonars and, when a wall is within 1.2 m, commands TURN-LEFT.  The
server executes the higher priority and tells the navigator which command won.
Runs in fast (virtual) time unless ``--realtime`` is given.
"""

from __future__ import annotations

import asyncio
import logging
from pathlib import Path

from commanding_sensors import Client, Command, Server, SimulatedRobot, World, clock
from commanding_sensors.tooling.runner import Parser, positive_seconds, seed_number

WORLD = Path(__file__).parent / "worlds" / "wall_between.toml"


async def navigator(nav: Client) -> None:
    while True:
        await nav.submit(Command.go_forward(speed=0.4))
        await asyncio.sleep(0.3)


async def wall_watcher(watcher: Client, robot: SimulatedRobot) -> None:
    while True:
        scan = await robot.read_sonars()  # sonars 22, 23, 0, 1 look ahead (+-37.5 deg)
        if min(scan.ranges[i] for i in (22, 23, 0, 1)) < 1.2:
            await watcher.submit(Command.turn_left(angle=45))


async def main(seconds: float, realtime: bool, seed: int) -> None:
    robot = SimulatedRobot(World.from_toml(WORLD), seed=seed, realtime=realtime)
    async with robot, Server(robot) as server:
        watcher = server.run_client("Wall Watcher", lambda c: wall_watcher(c, robot), priority=1)
        server.run_client("Simple Navigation", navigator, priority=9)
        await asyncio.sleep(seconds)
    print(
        f"travelled to {robot.true_pose.x:.2f}, {robot.true_pose.y:.2f}; "
        f"collisions: {len(robot.telemetry.of_kind('collision'))}; "
        f"wall watcher won {watcher.accepted} decisions"
    )


if __name__ == "__main__":
    parser = Parser(prog="python -m examples.two_clients", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--duration", type=positive_seconds, default=20.0, help="robot seconds (default 20)"
    )
    parser.add_argument("--seed", type=seed_number, default=1, help="random seed (default 1)")
    parser.add_argument("--realtime", action="store_true", help="advance with the wall clock")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    clock.run(main(args.duration, args.realtime, args.seed), realtime=args.realtime)
