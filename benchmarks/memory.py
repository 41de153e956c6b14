"""Resident memory over a long virtual run: growth per robot-second after warm-up.

Experiment 1's parts as :mod:`commanding_sensors.tooling.runner` wires them: a simulated
robot (sonar noise on, a bounded :class:`~commanding_sensors.sim.Telemetry`), the
server, the sensing hub, collision avoidance and the navigator, in the hallway.
Whenever the robot reaches the hallway's far room it is put back at the start,
so it keeps driving for the whole run (10,000 robot-seconds by default) in
virtual time.  No trace is kept: keeping one of a whole run is meant to grow.
The bumper contacts of the run are counted (the paper's clients do touch a wall
now and then over thousands of seconds); the memory is what is measured.

Resident memory is sampled (after a garbage collection) every ``sample_every``
robot-seconds; the growth is the least-squares slope of the samples after the
warm-up, in bytes per robot-second.  Linux (``/proc/self/statm``); elsewhere the
peak resident size stands in.  Prints one JSON line.

    python -m benchmarks.memory [robot-seconds]
"""

from __future__ import annotations

import asyncio
import gc
import json
import logging
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.common import resident_bytes
from commanding_sensors import clock
from commanding_sensors.clients import CollisionAvoidance, Navigator
from commanding_sensors.sensing import SensorHub
from commanding_sensors.sensors import ReactionConfig
from commanding_sensors.server import Server
from commanding_sensors.sim import SimConfig, SimulatedRobot, Telemetry, World
from commanding_sensors.sim.sensors import SonarConfig

WORLD = Path(__file__).resolve().parent.parent / "examples" / "worlds" / "hallway.toml"
WIDTH = 2.4  # m, the hallway's width (as experiment 1 configures collision avoidance)
END_X = 27.5  # m: the far room; the robot goes back to the start from there
TELEMETRY_LIMIT = 1000
WARM_UP = 1000.0  # robot-seconds before the growth is measured


@dataclass(frozen=True)
class Parts:
    """What runs: the simulated robot, the server and the sensing hub."""

    world: World
    robot: SimulatedRobot
    server: Server
    hub: SensorHub


async def keep_driving(
    seconds: float, every: float, sample: Callable[[float, Parts], None]
) -> Parts:
    """Experiment 1's parts for ``seconds`` robot-seconds, the robot put back at the
    start from the far room; ``sample(t, parts)`` every ``every`` robot-seconds."""
    world = World.from_toml(WORLD)
    config = SimConfig(sonar=SonarConfig(noise=0.01))
    robot = SimulatedRobot(world, seed=1, config=config, telemetry=Telemetry(TELEMETRY_LIMIT))
    loop = asyncio.get_running_loop()
    async with robot, Server(robot, seed=1) as server, SensorHub(server) as hub:
        hub.attach(CollisionAvoidance(sensors=ReactionConfig.for_corridor(WIDTH)))
        hub.attach(Navigator())
        parts = Parts(world, robot, server, hub)
        start = loop.time()
        next_sample = start
        while (now := loop.time()) < start + seconds:
            if robot.true_pose.x >= END_X:
                robot.place(*world.start)
            if now >= next_sample:
                sample(now - start, parts)
                next_sample += every
            await asyncio.sleep(0.25)
    return parts


async def measure(seconds: float, every: float) -> dict[str, float]:
    samples: list[tuple[float, int]] = []

    def sample(t: float, parts: Parts) -> None:
        gc.collect()
        samples.append((t, resident_bytes()))

    parts = await keep_driving(seconds, every, sample)
    t, rss = np.array(samples, dtype=np.float64).T
    after = t >= WARM_UP
    slope = float(np.polyfit(t[after], rss[after], 1)[0]) if after.sum() >= 2 else math.nan
    return {
        "frames": parts.hub.frames,
        "bumper_contacts": parts.hub.contacts,
        "rss_mb_after_warm_up": round(float(rss[after][0]) / 2**20, 2) if after.any() else 0.0,
        "rss_mb_at_end": round(float(rss[-1]) / 2**20, 2),
        "growth_bytes_per_robot_s": round(slope, 1),
    }


def main(seconds: float = 10_000.0) -> None:
    logging.disable(logging.WARNING)  # a contact's warning is counted, not printed
    started = time.perf_counter()
    figures = clock.run(measure(seconds, every=seconds / 40))
    print(
        json.dumps(
            {
                "benchmark": "resident memory: sim + server + hub + collision avoidance + "
                f"navigator, {seconds:g} robot-s in virtual time, telemetry limit "
                f"{TELEMETRY_LIMIT}, no trace",
                "robot_seconds": seconds,
                "warm_up_s": WARM_UP,
                **figures,
                "wall_s": round(time.perf_counter() - started, 1),
            }
        )
    )


if __name__ == "__main__":
    main(*(float(arg) for arg in sys.argv[1:2]))
