"""Emergency-stop benchmark (issue 9): ``python -m benchmarks.safety``.

Prints one JSON line with the trigger-to-stop latency of an emergency exit
(p50, p99, microseconds): the time from calling ``EmergencyExit.trigger()`` to the
moment the robot's ``stop`` is entered, with 0, 1,000 and 100,000 motion commands
pending, all in the same run.  Each trial runs under the worst conditions the
issue names together: three subscribers and INFO logging (to a null stream), the
pending commands spread over ten clients at every priority, and the arbiter busy
inside a long ``execute`` (so that they stay pending, as in a flood).

A trigger right after 100,000 submissions finds the processor's caches full of
them: every instruction of the stop path then runs several times slower, whatever
the path does.  So that the sizes differ only in how many commands are pending,
every trial, whatever its size, first does the same unrelated work (creating and
dropping ``CHURN`` futures, about what 100,000 submissions allocate) and then
triggers.

Targets: p99 under 100 µs at every size, and the 100,000 figure within 1.5 times
the 0 figure.  Wall-clock figures: run it on an idle machine.
"""

from __future__ import annotations

import asyncio
import io
import logging
import math
import sys
import time

from benchmarks.common import emit, percentile
from commanding_sensors import Command, Server
from commanding_sensors.testing import RecordingRobot

SIZES = (0, 1_000, 100_000)
TRIALS = {0: 300, 1_000: 300, 100_000: 40}
WARMUP = 5
CHURN = 100_000


async def trials(pending: int, count: int) -> list[float]:
    robot = RecordingRobot(keep=False, delay=math.inf)
    stopped_at = 0.0

    def at_stop() -> None:
        nonlocal stopped_at
        stopped_at = time.perf_counter()

    robot.on_stop = at_stop
    latencies: list[float] = []
    loop = asyncio.get_running_loop()
    async with Server(robot, deadman=None, execute_timeout=1e9, shutdown_timeout=0.01) as server:
        streams = [server.subscribe() for _ in range(3)]
        clients = [server.connect(f"c{i}", priority=1 + i) for i in range(10)]
        clients[0].submit_nowait(Command.go_forward(0.3))
        await asyncio.sleep(0.001)  # the arbiter is now inside an execute that never ends
        exit = server.emergency_exit("bumpers")
        command = Command.go_forward(0.3)
        for trial in range(WARMUP + count):
            futures = [clients[i % 10].submit_nowait(command) for i in range(pending)]
            churn = [loop.create_future() for _ in range(CHURN)]
            del churn
            start = time.perf_counter()
            await exit.trigger("benchmark")
            if trial >= WARMUP:
                latencies.append((stopped_at - start) * 1e6)
            exit.release()
            assert all(f.done() for f in futures)
            for stream in streams:
                stream._queue.clear()  # a reader that keeps up
            await asyncio.sleep(0)
    return latencies


class _Discard(io.TextIOBase):
    def write(self, text: str) -> int:
        return len(text)


async def main() -> dict[str, object]:
    logging.getLogger("commanding_sensors").setLevel(logging.INFO)
    handler = logging.StreamHandler(_Discard())  # formats every record, keeps none
    logging.getLogger().addHandler(handler)
    report: dict[str, object] = {"benchmark": "safety", "unit": "us"}
    figures: dict[int, dict[str, float]] = {}
    for size in SIZES:
        print(f"... {size:,} pending, {TRIALS[size]} trials", file=sys.stderr)
        values = await trials(size, TRIALS[size])
        figures[size] = {
            "p50": percentile(values, 50),
            "p99": percentile(values, 99),
            "max": max(values),
            "trials": len(values),
        }
        report[f"pending_{size}"] = figures[size]
    logging.getLogger().removeHandler(handler)
    ratio = figures[100_000]["p99"] / figures[0]["p99"]
    report["targets"] = {
        "p99_under_100us": all(f["p99"] < 100 for f in figures.values()),
        "p99_ratio_100k_to_0": ratio,
        "p99_ratio_ok": ratio <= 1.5,
    }
    return report


if __name__ == "__main__":
    emit(asyncio.run(main()))
    sys.exit(0)
