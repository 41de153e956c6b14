"""Arbitration benchmark (issue 2): ``python -m benchmarks.arbitration``.

Prints one JSON line with, for 1, 10 and 100 clients:

- ``latency_us``: submit-to-``execute`` latency (p50, p99, microseconds) while each
  client submits at random moments (uniform gaps of 0 to ``GAP`` seconds);
- ``decisions_per_s``: decisions per second while every client submits its next
  command as soon as it has its last verdict (a flood).  With n clients flooding,
  each decision settles about n commands at once, so decisions per second fall as
  n grows while ``commands_per_s`` (commands answered per second) rises;

- ``commands_per_cpu_s``: the same flood's commands per second of this process's
  CPU time, a detail that varies less than the wall-clock figure on a shared
  machine (the targets are on the wall-clock ones);

and, measured in the same run, the baseline: the p50 and p99 of a bare
``asyncio.Queue`` hand-off between two tasks at the same random moments; and the
growth of resident memory over 1,000,000 commands through the server.
The robot's ``execute`` returns at once.  Wall-clock figures: run it on an idle
machine, and compare ratios rather than absolute values across machines.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import random
import sys
import time

from benchmarks.common import emit, percentile, resident_bytes
from commanding_sensors import Command, Server
from commanding_sensors.testing import RecordingRobot

GAP = 0.002  # s: each client waits uniform(0, GAP) between two submissions
LATENCY_SAMPLES = 20_000
FLOOD_SECONDS = 2.0
MEMORY_COMMANDS = 1_000_000


class TimingRobot(RecordingRobot):
    """Notes when each command reaches ``execute``; returns at once."""

    def __init__(self) -> None:
        super().__init__(keep=False)
        self.reached: dict[int, float] = {}

    async def execute(self, command: Command) -> None:
        self.reached[id(command)] = time.perf_counter()
        self.executed_count += 1


async def queue_handoff(samples: int) -> dict[str, float]:
    queue: asyncio.Queue[float] = asyncio.Queue()
    latencies: list[float] = []
    rng = random.Random(1)

    async def producer() -> None:
        for _ in range(samples):
            await asyncio.sleep(rng.uniform(0, GAP))
            queue.put_nowait(time.perf_counter())

    async def consumer() -> None:
        for _ in range(samples):
            sent = await queue.get()
            latencies.append((time.perf_counter() - sent) * 1e6)

    async with asyncio.TaskGroup() as tg:
        tg.create_task(producer())
        tg.create_task(consumer())
    return {"p50": percentile(latencies, 50), "p99": percentile(latencies, 99)}


async def latency(clients: int, samples: int) -> dict[str, float]:
    robot = TimingRobot()
    latencies: list[float] = []
    per_client = max(1, samples // clients)
    async with Server(robot, deadman=None) as server:

        async def client_loop(index: int) -> None:
            client = server.connect(f"client-{index}", priority=1 + index % 10)
            rng = random.Random(index)
            for n in range(per_client):
                await asyncio.sleep(rng.uniform(0, GAP))
                command = Command.go_forward(0.01 * (n % 50 + 1))
                sent = time.perf_counter()
                verdict = await client.submit(command)
                reached = robot.reached.pop(id(command), None)
                if reached is not None:
                    latencies.append((reached - sent) * 1e6)
                assert verdict.outcome.value in ("accepted", "rejected")

        async with asyncio.TaskGroup() as tg:
            for index in range(clients):
                tg.create_task(client_loop(index))
    return {
        "p50": percentile(latencies, 50),
        "p99": percentile(latencies, 99),
        "executed": len(latencies),
    }


async def flood(clients: int, seconds: float, commands: int | None = None) -> dict[str, float]:
    """Every client submits again as soon as it has its verdict.  Stops after
    ``seconds`` or after ``commands`` submissions in all."""
    robot = TimingRobot()
    submitted = 0
    memory: dict[str, float] = {}
    async with Server(robot, deadman=None) as server:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + seconds
        command = Command.go_forward(0.3)

        async def client_loop(index: int) -> None:
            nonlocal submitted
            client = server.connect(f"client-{index}", priority=1 + index % 10)
            while True:
                if commands is None:
                    if loop.time() > deadline:
                        return
                elif submitted >= commands:
                    return
                submitted += 1
                if commands is not None and submitted == commands // 10:
                    gc.collect()
                    memory["after_warmup"] = resident_bytes()
                await client.submit(command)
                robot.reached.clear()

        started, cpu_started = time.perf_counter(), time.process_time()
        first_decision = server.decision_count
        async with asyncio.TaskGroup() as tg:
            for index in range(clients):
                tg.create_task(client_loop(index))
        elapsed = time.perf_counter() - started
        cpu = time.process_time() - cpu_started
        decisions = server.decision_count - first_decision
    result = {
        "decisions_per_s": decisions / elapsed,
        "commands_per_s": submitted / elapsed,
        "commands_per_cpu_s": submitted / cpu,
    }
    if commands is not None:
        gc.collect()
        result["memory_growth_mb"] = (resident_bytes() - memory["after_warmup"]) / 1e6
        result["commands"] = submitted
    return result


async def main() -> dict[str, object]:
    logging.disable(logging.CRITICAL)
    baseline = await queue_handoff(LATENCY_SAMPLES)
    report: dict[str, object] = {"benchmark": "arbitration", "queue_handoff_us": baseline}
    for clients in (1, 10, 100):
        print(f"... {clients} clients", file=sys.stderr)
        lat = await latency(clients, LATENCY_SAMPLES)
        fl = await flood(clients, FLOOD_SECONDS)
        report[f"clients_{clients}"] = {
            "latency_us": {"p50": lat["p50"], "p99": lat["p99"]},
            "decisions_per_s": fl["decisions_per_s"],
            "commands_per_s": fl["commands_per_s"],
            "commands_per_cpu_s": fl["commands_per_cpu_s"],
        }
    print(f"... {MEMORY_COMMANDS:,} commands for the memory figure", file=sys.stderr)
    memory = await flood(10, seconds=1e9, commands=MEMORY_COMMANDS)
    report["memory"] = {
        "commands": memory["commands"],
        "clients": 10,
        "growth_mb": memory["memory_growth_mb"],
    }
    ten, one = report["clients_10"], report["clients_1"]
    assert isinstance(ten, dict) and isinstance(one, dict)
    report["targets"] = {
        "p99_ratio_to_queue": ten["latency_us"]["p99"] / baseline["p99"],
        # issue 10: the 10-client p99 at most 3 times the bare hand-off's
        "p99_ratio_ok": ten["latency_us"]["p99"] <= 3 * baseline["p99"],
        # issue 10: one command per decision (one client), at least 50,000/s
        "decisions_capacity_ok": one["decisions_per_s"] >= 50_000,
        # issue 10: 10 clients flooding, at least 200,000 commands/s (each decision
        # settles ~10 commands at once, see clients_10.decisions_per_s)
        "flood_commands_ok": ten["commands_per_s"] >= 200_000,
        "memory_ok": memory["memory_growth_mb"] < 5,
    }
    return report


if __name__ == "__main__":
    emit(asyncio.run(main()))
    sys.exit(0)
