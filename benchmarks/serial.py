"""Round-trip time over a pseudo-terminal, beside the frames' time on a real wire.

A motion command (``GO-FRWD`` and its ``ACK``) and a full sonar read
(``READ-SONARS`` and a 24-sonar ``SONARS`` reply) go through the real driver, a
real pseudo-terminal and the real emulator (a :class:`RecordingRobot` behind it,
so the robot itself costs nothing).  Both ends run in this one process on one
event loop, so the time is the sum of both sides' software plus the kernel's pty,
an upper bound on either side alone.  A pty moves bytes at no baud rate, so the
round trip is all software; the wire time of the same frames at a baud rate is
their bytes x 10 bits (8N1) / baud.  The *share* is software / wire time.

Target (issue 6): under 10 % of the wire time at 9600 baud, under 50 % at 115200.

Memory (issue 9): a long-lived session, the driver and the emulator serving the
simulator as ``python -m commanding_sensors.emulator`` does, mostly reads with a
command now and then; the resident set's growth after warm-up, in bytes per 1,000
requests.  Target: flat (a few hundred bytes per 1,000 requests is the allocator's
noise, not a leak; the 286 MB of issue 9 was 900,000 bytes per 1,000).

ARCOS (issue 11): the Pioneer driver and the ARCOS emulator (the simulator behind
it) over a pty.  ARCOS acknowledges nothing: a command's round trip is from
``execute`` to the first SIP that reflects it, which mostly waits for the next SIP
(one every 100 ms).  The software's part is measured leg by leg on the one event
loop: from ``execute`` to the emulator handing the command to the robot, and from
the emulator starting the confirming SIP to the driver having decoded it.  Its
share is reported against the 100 ms SIP period and against the wire time of the
command and the SIP at 9600 and 115200 baud.

    python -m benchmarks.serial
"""

from __future__ import annotations

import asyncio
import gc
import json
import random
import resource
import statistics
import time
from collections.abc import Awaitable, Callable
from typing import Any

from commanding_sensors import Command, RobotState, World
from commanding_sensors.description import load_description
from commanding_sensors.pioneer import PioneerRobot
from commanding_sensors.pioneer import serve as serve_arcos
from commanding_sensors.pioneer.protocol import Op, encode_command
from commanding_sensors.serial.codec import Codec
from commanding_sensors.serial.driver import BITS_PER_BYTE, SerialRobot
from commanding_sensors.serial.emulator import serve
from commanding_sensors.serial.messages import Ack, Execute, Read, Reading, Sonars
from commanding_sensors.sim import SimulatedRobot
from commanding_sensors.testing import RecordingRobot
from commanding_sensors.tooling.emulator import ROBOTS, parse_args

BAUDS = (9600, 115200)
TARGETS = {9600: 0.10, 115200: 0.50}
WARMUP = 50
ROUNDS = {"motion": 1000, "sonar": 500}
MEMORY_WARMUP = 5000
MEMORY_ROUNDS = 40_000


def frame_bytes(*messages: Any) -> int:
    codec = Codec()
    return sum(len(codec.encode(0, m)) for m in messages)


async def timings(call: Callable[[], Awaitable[object]], rounds: int) -> list[float]:
    for _ in range(WARMUP):
        await call()
    out = []
    for _ in range(rounds):
        start = time.perf_counter()
        await call()
        out.append(time.perf_counter() - start)
    return out


def summary(samples: list[float], wire_bytes: int) -> dict[str, Any]:
    cuts = statistics.quantiles(samples, n=100)
    p50, p99 = statistics.median(samples), cuts[98]
    out: dict[str, Any] = {
        "p50_ms": round(p50 * 1e3, 3),
        "p99_ms": round(p99 * 1e3, 3),
        "frame_bytes": wire_bytes,
    }
    for baud in BAUDS:
        wire = wire_bytes * BITS_PER_BYTE / baud
        out[f"wire_ms_{baud}"] = round(wire * 1e3, 2)
        out[f"share_p50_{baud}"] = round(p50 / wire, 4)
        out[f"share_p99_{baud}"] = round(p99 / wire, 4)
    return out


def resident_bytes() -> int:
    """This process's resident set now (Linux ``/proc``), else its peak."""
    try:
        with open("/proc/self/statm") as statm:
            return int(statm.read().split()[1]) * resource.getpagesize()
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


async def memory(rounds: int = MEMORY_ROUNDS) -> dict[str, Any]:
    """Resident-set growth of a driver + emulator session over ``rounds`` requests."""
    serving = ROBOTS["sim"](parse_args([]))
    robot = serving.robot
    assert isinstance(robot, SimulatedRobot)

    async def session(count: int, driver: SerialRobot) -> None:
        for i in range(count):
            if i % 100 == 0:
                await driver.execute(Command.turn_left(1.0 + i % 7))
            await (driver.read_bumpers() if i % 2 else driver.read_state())

    async with robot:
        async with serve(robot, watchdog=None, on_session=serving.on_session) as served:
            async with SerialRobot(served.path, keepalive=None) as driver:
                await session(MEMORY_WARMUP, driver)
                gc.collect()
                before = resident_bytes()
                await session(rounds, driver)
                gc.collect()
                grown = resident_bytes() - before
                requests = served.emulator.stats.requests
                remembered = served.emulator.sessions.remembered
    return {
        "requests": requests,
        "rss_mb": round(before / 1e6, 1),
        "rss_growth_bytes": grown,
        "bytes_per_1000_requests": round(grown * 1000 / rounds),
        "commands_remembered": remembered,
    }


ARCOS_ROUNDS = 80
SIP_PERIOD = 0.1


class Timed:
    """The simulator, with the times the emulator called it: when it carried out
    each command, and when it started each SIP (its ``read_state``)."""

    def __init__(self, robot: SimulatedRobot) -> None:
        self.robot = robot
        self.limits = robot.limits
        self.executed: list[float] = []
        self.sip_started: list[float] = []

    async def execute(self, command: Command) -> None:
        self.executed.append(asyncio.get_running_loop().time())
        await self.robot.execute(command)

    async def stop(self) -> None:
        await self.robot.stop()

    async def read_state(self) -> RobotState:
        self.sip_started.append(asyncio.get_running_loop().time())
        return await self.robot.read_state()

    async def read_sonars(self) -> Any:
        return await self.robot.read_sonars()

    async def read_infrared(self) -> Any:
        return await self.robot.read_infrared()

    async def read_bumpers(self) -> Any:
        return await self.robot.read_bumpers()


async def arcos(rounds: int = ARCOS_ROUNDS) -> dict[str, Any]:
    """A command's round trip over ARCOS, and the software's share of it."""
    world = World.from_toml("examples/worlds/hallway.toml")
    sim = SimulatedRobot(world, seed=1, realtime=True, description=load_description("p3dx"))
    timed = Timed(sim)
    loop = asyncio.get_running_loop()
    trips, software = [], []
    phases = random.Random(1)
    async with sim, serve_arcos(timed) as served, PioneerRobot(served.path) as driver:
        for i in range(rounds):
            goal = 0.3 if i % 2 else -0.3
            command = Command.velocity(0.0, goal)  # turning in place, each way in turn
            before = len(timed.executed)
            start = loop.time()
            await driver.execute(command)
            confirmed = (await driver.read_state()).time
            executed = timed.executed[before]
            sip_start = max(t for t in timed.sip_started if t <= confirmed)
            trips.append(confirmed - start)
            software.append((executed - start) + (confirmed - sip_start))
            # The next command from a steady speed, at a random moment of the SIP
            # period (a reversal half-way would take a second SIP to show).
            for _ in range(20):
                if abs((await driver.read_state()).angular - goal) <= 0.02:
                    break
                await asyncio.sleep(SIP_PERIOD / 2)
            await asyncio.sleep(phases.uniform(0.0, SIP_PERIOD))
        sip_bytes = driver.stats.bytes_received / max(1, driver.stats.sips)
        assert driver.stats.unconfirmed == 0
    command_bytes = len(encode_command(Op.VEL, 0)) + len(encode_command(Op.RVEL, -17))
    cuts = statistics.quantiles(software, n=100)
    p50, p90, p99 = statistics.median(software), cuts[89], cuts[98]
    out: dict[str, Any] = {
        "rounds": rounds,
        "round_trip_p50_ms": round(statistics.median(trips) * 1e3, 2),
        "round_trip_p99_ms": round(statistics.quantiles(trips, n=100)[98] * 1e3, 2),
        "software_p50_ms": round(p50 * 1e3, 3),
        "software_p90_ms": round(p90 * 1e3, 3),
        "software_p99_ms": round(p99 * 1e3, 3),
        "sip_period_ms": SIP_PERIOD * 1e3,
        "software_share_of_sip_period_p50": round(p50 / SIP_PERIOD, 4),
        "software_share_of_sip_period_p99": round(p99 / SIP_PERIOD, 4),
        "command_bytes": command_bytes,
        "sip_bytes_mean": round(sip_bytes, 1),
    }
    for baud in BAUDS:
        wire = (command_bytes + sip_bytes) * BITS_PER_BYTE / baud
        out[f"wire_ms_{baud}"] = round(wire * 1e3, 2)
        out[f"software_share_of_wire_p50_{baud}"] = round(p50 / wire, 4)
        out[f"software_share_of_wire_p99_{baud}"] = round(p99 / wire, 4)
    return out


async def main() -> dict[str, Any]:
    robot = RecordingRobot(keep=False)
    async with serve(robot, watchdog=None) as served:
        async with SerialRobot(served.path, keepalive=None) as driver:
            go = Command.go_forward(0.3)
            gc.collect()
            gc.disable()
            try:
                motion = await timings(lambda: driver.execute(go), ROUNDS["motion"])
                sonar = await timings(driver.read_sonars, ROUNDS["sonar"])
            finally:
                gc.enable()
            scan = await driver.read_sonars()
            assert driver.stats.retries == 0
    sonar_reply = Sonars(0.0, scan.pose, scan.ranges, tuple(0.0 for _ in scan.ranges))
    result: dict[str, Any] = {
        "benchmark": "serial round trip over a pty (driver + emulator in one process)",
        "motion": summary(motion, frame_bytes(Execute(go), Ack())),
        "sonar": summary(sonar, frame_bytes(Read(Reading.SONARS), sonar_reply)),
        "target_share": {str(b): t for b, t in TARGETS.items()},
    }
    result["meets_target"] = all(
        result[kind][f"share_p99_{baud}"] < share
        for kind in ("motion", "sonar")
        for baud, share in TARGETS.items()
    )
    result["memory"] = await memory()
    result["arcos"] = await arcos()
    return result


if __name__ == "__main__":
    print(json.dumps(asyncio.run(main())))
