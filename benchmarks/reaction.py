"""Reaction time: from a sonar reading that crosses the close threshold to the
collision-avoidance command reaching the robot's ``execute``.

The robot is a scripted low-level controller (no physics: the time measured is
the library's, not the simulator's): it always reports moving forward, and every
other sonar scan has an obstacle 0.3 m ahead (LS-FRWD close, threshold 0.45 m),
the others nothing near.  The clock starts when ``read_sonars`` returns the close
scan and stops when collision avoidance's TURN reaches ``execute``: the sensing
task's frame, its publication to every subscriber, collision avoidance's logical
sensors and table, the hold until every subscriber reacted, the arbiter's
decision.  Besides collision avoidance, 3 or 39 navigators subscribe to the same
readings and submit GO-FRWD on each, so each decision weighs 4 or 40 commands.
Real-time event loop.  Prints one JSON line.

    python -m benchmarks.reaction
"""

from __future__ import annotations

import asyncio
import json
import time

from benchmarks.common import percentile
from commanding_sensors import Command, CommandName, Motion, Pose, RobotState, Server, SonarScan
from commanding_sensors.clients import AvoidanceConfig, CollisionAvoidance, Navigator
from commanding_sensors.robot import SONAR_COUNT
from commanding_sensors.sensing import HubConfig, SensorHub
from commanding_sensors.testing import RecordingRobot

FRONT = (21, 22, 23, 0, 1, 2)
SAMPLES = 1000
WARM_UP = 50
"""the first readings (imports, first allocations) are not counted"""


class ScriptedRobot(RecordingRobot):
    """Always moving forward; every other scan has an obstacle ahead."""

    def __init__(self) -> None:
        super().__init__(keep=False)
        self.scans = 0
        self.close_at: int | None = None  # perf_counter_ns of the last close scan
        self.latencies: list[float] = []
        self.enough = asyncio.Event()
        self.far = (5.0,) * SONAR_COUNT
        self.near = tuple(0.3 if i in FRONT else 5.0 for i in range(SONAR_COUNT))

    async def read_sonars(self) -> SonarScan:
        self.scans += 1
        now = asyncio.get_running_loop().time()
        close = self.scans % 2 == 0
        scan = SonarScan(
            time=now,
            ranges=self.near if close else self.far,
            times=(now,) * SONAR_COUNT,
            pose=Pose(0.0, 0.0, 0.0),
        )
        self.close_at = time.perf_counter_ns() if close else None
        return scan

    async def read_state(self) -> RobotState:
        now = asyncio.get_running_loop().time()
        return RobotState(
            time=now, pose=Pose(0, 0, 0), linear=0.3, angular=0, motion=Motion.FORWARD
        )

    async def execute(self, command: Command) -> None:
        if command.name is CommandName.TURN_LEFT or command.name is CommandName.TURN_RIGHT:
            if self.close_at is not None:
                self.latencies.append((time.perf_counter_ns() - self.close_at) / 1e6)
                self.close_at = None
                if len(self.latencies) >= WARM_UP + SAMPLES:
                    self.enough.set()
        await super().execute(command)


async def measure(clients: int) -> dict[str, float]:
    robot = ScriptedRobot()
    async with (
        Server(robot, deadman=None) as server,
        SensorHub(server, config=HubConfig(period=0.002, bumper_period=None)) as hub,
    ):
        hub.attach(CollisionAvoidance(config=AvoidanceConfig(reset_first=False)))
        for i in range(clients - 1):
            hub.attach(Navigator(name=f"navigator {i + 1}", reset_first=False))
        await robot.enough.wait()
    samples = robot.latencies[WARM_UP:]
    return {
        "p50_ms": round(percentile(samples, 50), 4),
        "p99_ms": round(percentile(samples, 99), 4),
        "samples": len(samples),
    }


def main() -> None:
    few = asyncio.run(measure(4))
    many = asyncio.run(measure(40))
    print(
        json.dumps(
            {
                "benchmark": "reaction",
                "from": "sonar reading crossing the close threshold",
                "to": "collision avoidance's command at the robot's execute",
                "clients_4": few,
                "clients_40": many,
                "p99_ratio_40_to_4": round(many["p99_ms"] / few["p99_ms"], 2),
                "target": "p99 < 1 ms; 40 clients at most 2x 4 clients",
                "meets_target": max(few["p99_ms"], many["p99_ms"]) < 1.0
                and many["p99_ms"] <= 2 * few["p99_ms"],
            }
        )
    )


if __name__ == "__main__":
    main()
