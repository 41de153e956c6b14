"""The Create 2 backend's timings: the stream parser, a command's way to the
wheels over a pseudo-terminal, the host deadman and a cliff's stop.

- ``decode_us_per_frame``: the sans-I/O stream decoder on the driver's 41-byte
  frames, fed in 64-byte chunks (the OI's budget is one frame every 15 ms).
- ``command_ms``: ``execute(GO-FRWD)`` on the driver to the emulator having set
  the simulated robot's wheels (``Create2Emulator.values[41]``), the real driver,
  pty and emulator on one event loop: an upper bound on either side's software.
- ``deadman_s``: the last command to the wheels at zero with no further command
  (target: the 0.5 s deadman plus at most a tick of the driver's keeper, 50 ms).
- ``cliff_ms``: a cliff under the simulated robot in Safe mode to the driver's
  emergency (the emulator's 15 ms sample, then the next stream frame).

    python -m benchmarks.create2
"""

from __future__ import annotations

import asyncio
import functools
import time
from collections.abc import Callable
from pathlib import Path

from benchmarks.common import emit, percentile
from commanding_sensors import Command, Motion
from commanding_sensors.create2 import oi
from commanding_sensors.create2.driver import STREAM_IDS, Create2Robot
from commanding_sensors.create2.emulator import serve_create2
from commanding_sensors.create2.oi import Hazards
from commanding_sensors.sim import SimulatedRobot, World

WORLD = Path(__file__).resolve().parent.parent / "examples" / "worlds" / "wall_between.toml"


def _is(values: dict[int, int], packet: int, want: int) -> bool:
    return values.get(packet) == want


async def until(condition: Callable[[], bool], poll: float = 0.001) -> None:
    """Poll ``condition`` (state of several objects; no event to wait on)."""
    while not condition():  # noqa: ASYNC110
        await asyncio.sleep(poll)


def decode_cost(frames: int = 20_000) -> float:
    values = {7: 0, 35: 2, 43: 1234, 44: 4321, 45: 3, 46: 800}
    wire = b"".join(oi.encode_stream_frame(STREAM_IDS, values) for _ in range(frames))
    decoder = oi.StreamDecoder(STREAM_IDS)
    started = time.perf_counter()
    got = 0
    for at in range(0, len(wire), 64):
        got += len(decoder.feed(wire[at : at + 64]))
    assert got == frames
    return (time.perf_counter() - started) / frames * 1e6


async def over_the_pty() -> dict[str, float]:
    sim = SimulatedRobot(World.from_toml(WORLD), realtime=True)
    hazard = Hazards()
    async with (
        serve_create2(sim, hazards=lambda: hazard) as served,
        Create2Robot(served.path, deadman=0.5) as robot,
    ):
        values = served.emulator.values
        latencies = []
        for k in range(60):
            speed = 0.1 + 0.001 * (k % 50)
            want = round(speed * 1000)
            started = time.perf_counter()
            await robot.execute(Command.go_forward(speed))
            await until(functools.partial(_is, values, 41, want), 0)
            latencies.append((time.perf_counter() - started) * 1000)
            await asyncio.sleep(0.02)
        await until(lambda: values.get(41) == 0)  # no command since the one at `started`
        deadman = time.perf_counter() - started
        # a cliff: Safe mode falls back, the driver reports it
        await robot.execute(Command.go_forward(0.2))
        await until(lambda: sim.motion is Motion.FORWARD)
        cliff_started = time.perf_counter()
        hazard = Hazards(cliffs=(False, True, True, False))
        await until(lambda: robot.emergency is not None)
        cliff = (time.perf_counter() - cliff_started) * 1000
    return {
        "command_ms_p50": percentile(latencies, 50),
        "command_ms_p99": percentile(latencies, 99),
        "deadman_s": deadman,
        "cliff_ms": cliff,
    }


def main() -> None:
    report: dict[str, object] = {"benchmark": "create2", "decode_us_per_frame": decode_cost()}
    report.update(asyncio.run(asyncio.wait_for(over_the_pty(), 60)))
    emit(report)


if __name__ == "__main__":
    main()
