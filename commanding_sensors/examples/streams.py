"""Two streams, with and without a control hold: ``python -m examples.streams``.

A navigator (priority 9) sends a VELOCITY every 50 ms for 5 s; a teleop client
(priority 1) sends one every 100 ms from 1 s to 4 s.  Under the paper's rule
(hold 0) every navigator command that arrives between two teleop commands wins
its decision and the robot shakes between the two; with ``hold=0.3`` for teleop
(twist_mux's timeout) no navigator command runs while teleop streams, and the
robot switches exactly twice: to teleop, and back to the navigator 0.3 s after
teleop's last command.  Runs in virtual time on the simulated LABMATE.
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
from dataclasses import dataclass
from pathlib import Path

from commanding_sensors import Client, Command, Outcome, Server, SimulatedRobot, World, clock

WORLD = Path(__file__).parent / "worlds" / "hallway.toml"
SECONDS = 5.0
NAVIGATOR = Command.velocity(0.3, 0.0)
TELEOP = Command.velocity(0.2, 0.2)
TELEOP_FROM, TELEOP_UNTIL = 1.0, 4.0


@dataclass(frozen=True)
class StreamRun:
    """What one run did: ``executed`` lists (time, client) of every accepted command."""

    hold: float
    executed: tuple[tuple[float, str], ...]
    teleop_sent: int
    navigator_sent: int

    @property
    def switches(self) -> int:
        """How many times the robot went from one client's command to the other's."""
        clients = [client for _, client in self.executed]
        return sum(a != b for a, b in itertools.pairwise(clients))

    def accepted(self, client: str, start: float = 0.0, end: float = SECONDS) -> int:
        return sum(client == c and start <= t <= end for t, c in self.executed)

    def summary(self) -> str:
        during = self.accepted("navigator", TELEOP_FROM, TELEOP_UNTIL)
        return (
            f"hold {self.hold:g} s: navigator {self.accepted('navigator')} of "
            f"{self.navigator_sent} accepted ({during} while teleop streams), teleop "
            f"{self.accepted('teleop')} of {self.teleop_sent}; the robot switched "
            f"{self.switches} times"
        )


async def stream(client: Client, command: Command, period: float, start: float, end: float) -> int:
    """Submit ``command`` every ``period`` s from ``start`` to ``end`` (loop time,
    on a fixed schedule); how many were sent."""
    loop = asyncio.get_running_loop()
    sent = 0
    while (at := start + sent * period) <= end + 1e-9:
        await asyncio.sleep(max(0.0, at - loop.time()))
        await client.submit(command)
        sent += 1
    return sent


async def run(hold: float, seed: int = 1) -> StreamRun:
    """The scenario once, with ``hold`` seconds for teleop (0: the paper's rule)."""
    robot = SimulatedRobot(World.from_toml(WORLD), seed=seed)
    executed: list[tuple[float, str]] = []
    async with robot, Server(robot, deadman=None) as server:
        navigator = server.connect("navigator", priority=9)
        teleop = server.connect("teleop", priority=1, hold=hold)
        async with server.records() as records:

            async def note() -> None:
                async for record in records:
                    if record.kind == "verdict" and record.outcome is Outcome.ACCEPTED:
                        executed.append((round(record.decided_at, 6), record.client))

            async with asyncio.TaskGroup() as tasks:
                watcher = tasks.create_task(note())
                start = asyncio.get_running_loop().time()
                nav_sent = tasks.create_task(
                    stream(navigator, NAVIGATOR, 0.05, start, start + SECONDS)
                )
                teleop_sent = tasks.create_task(
                    stream(teleop, TELEOP, 0.1, start + TELEOP_FROM, start + TELEOP_UNTIL)
                )
                await asyncio.wait({nav_sent, teleop_sent})
                await asyncio.sleep(0)
                watcher.cancel()
    return StreamRun(
        hold, tuple((t - start, c) for t, c in executed), teleop_sent.result(), nav_sent.result()
    )


async def main(seed: int) -> None:
    for hold in (0.0, 0.3):
        print((await run(hold, seed)).summary())


if __name__ == "__main__":
    parser = argparse.ArgumentParser(
        prog="python -m examples.streams", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    clock.run(main(args.seed), realtime=False)
