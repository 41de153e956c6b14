"""Remote clients over Zenoh against local ones, in the same run.

``python -m benchmarks.remote`` prints one JSON line:

- ``local_us``/``remote_us``: submit-to-execute latency (p50, p99, µs) of one
  client submitting one command at a time, local (in the server's process) and
  remote (another process, peer to peer over tcp/127.0.0.1).  The remote
  process stamps each submission with ``time.perf_counter`` and the robot stamps
  each execute with it (the same monotonic clock in both processes on Linux);
  targets: remote p50 < 300 µs, p99 < 2 ms.
- ``zenoh_floor_us``: the same path with nothing of ours on it, in the same run:
  the remote process puts 100 bytes (on the bridge's own link, published as a
  submission is), a subscriber of the server's session carries each into the
  event loop with ``call_soon_threadsafe``, where it is stamped (p50, p99, µs).
  ``remote_us`` minus this is what the library adds: encoding and validating,
  the bridge, arbitration, the execute.
- ``exit_trigger_to_stop_us``: from a remote ``emergency_exit(...).trigger()`` to
  the robot's ``stop`` at the server (p50, p99, µs).
- ``commands_per_s_10_remote``: verdicts per second for 10 remote clients in 10
  processes, each submitting one command at a time for ``LOAD_SECONDS``.
- ``disconnect_after_kill_ms`` / ``disconnect_after_stop_ms``: from the signal
  to the server's disconnect notice (median of the trials), for SIGKILL (target
  < 100 ms) and SIGSTOP (target < 2 lease periods); ``lease_ms``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import signal
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

import zenoh

from benchmarks.common import emit, percentile
from commanding_sensors import Command, Server
from commanding_sensors.remote import ServeBridge, ZenohSettings
from commanding_sensors.server import Notice
from commanding_sensors.testing import RecordingRobot

ROOT = Path(__file__).resolve().parent.parent
SUBMITS = 2000
LOAD_CLIENTS = 10
LOAD_SECONDS = 3.0
TRIALS = 3
EXITS = 200
LEASE = 1.0

# The remote side: "latency N" (N submits one at a time, their stamps printed),
# "floor N" (N bare Zenoh puts, each after the server's echo of the last, their
# stamps printed), "exit N" (N triggers of an emergency exit, each released, their stamps printed),
# "load SECONDS START" (submits until SECONDS after the wall time START, the
# count printed) or "idle" (waits to be killed or frozen).
PEER = r"""
import asyncio, json, sys, time
import zenoh
from commanding_sensors import Command
from commanding_sensors.remote import RemoteServer, ZenohSettings

FLOOR = "commanding_sensors/sim/floor"

async def main(endpoint, name, mode, *rest):
    settings = ZenohSettings(connect=(endpoint,), lease=float(rest[-1]))
    async with RemoteServer(settings=settings, timeout=5) as remote:
        if mode == "floor":
            loop, echoed = asyncio.get_running_loop(), asyncio.Event()
            ping = remote.session.declare_publisher(
                FLOOR + "/ping", congestion_control=zenoh.CongestionControl.DROP, express=True
            )
            pong = remote.session.declare_subscriber(
                FLOOR + "/pong",
                zenoh.handlers.Callback(
                    lambda _: loop.call_soon_threadsafe(echoed.set), indirect=False
                ),
            )
            await asyncio.sleep(0.5)  # the server's subscriber known here
            stamps, payload = [], bytes(100)
            for _ in range(int(rest[0])):
                echoed.clear()
                stamps.append(time.perf_counter())
                ping.put(payload)
                await asyncio.wait_for(echoed.wait(), 5)
            pong.undeclare()
            ping.undeclare()
            print(json.dumps(stamps), flush=True)
            return
        client = await remote.connect(name, priority=5)
        command = Command.go_forward(0.2)
        if mode == "latency":
            stamps = []
            for _ in range(int(rest[0])):
                stamps.append(time.perf_counter())
                await client.submit(command)
            print(json.dumps(stamps), flush=True)
        elif mode == "exit":
            panel, stamps = remote.emergency_exit("panel"), []
            for _ in range(int(rest[0])):
                stamps.append(time.perf_counter())
                await panel.trigger("benchmark")
                await panel.release()
            print(json.dumps(stamps), flush=True)
        elif mode == "load":
            await asyncio.sleep(max(0.0, float(rest[1]) - time.time()))
            end, count = time.time() + float(rest[0]), 0
            while time.time() < end:
                await client.submit(command)
                count += 1
            print(count, flush=True)
        else:
            print("ready", flush=True)
            await asyncio.sleep(3600)

asyncio.run(main(*sys.argv[1:]))
"""
FLOOR = "commanding_sensors/sim/floor"  # (the same in PEER)


def free_endpoint() -> str:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{probe.getsockname()[1]}"


async def peer(endpoint: str, name: str, *args: str) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable, "-c", PEER, endpoint, name, *args, str(LEASE),
        stdout=subprocess.PIPE, cwd=ROOT,
    )  # fmt: skip


async def zenoh_floor(bridge: ServeBridge, endpoint: str) -> list[float]:
    """Bare Zenoh puts from a remote process into the server's event loop, one
    at a time (see ``zenoh_floor_us`` in the module's docstring)."""
    loop = asyncio.get_running_loop()
    arrived: list[float] = []
    pong = bridge.session.declare_publisher(
        FLOOR + "/pong", congestion_control=zenoh.CongestionControl.DROP, express=True
    )

    def on_loop() -> None:
        arrived.append(time.perf_counter())
        pong.put(b"")

    def received(_: zenoh.Sample) -> None:
        loop.call_soon_threadsafe(on_loop)

    ping = bridge.session.declare_subscriber(
        FLOOR + "/ping", zenoh.handlers.Callback(received, indirect=False)
    )
    try:
        process = await peer(endpoint, "floor", "floor", str(SUBMITS))
        out, _ = await process.communicate()
    finally:
        ping.undeclare()
        pong.undeclare()
    return [e - s for s, e in zip(json.loads(out), arrived, strict=True)]


def us(values: list[float]) -> dict[str, float]:
    return {"p50": percentile(values, 50) * 1e6, "p99": percentile(values, 99) * 1e6}


async def main() -> dict[str, object]:
    executed: list[float] = []
    robot = RecordingRobot(keep=False, on_execute=lambda c: executed.append(time.perf_counter()))
    endpoint = free_endpoint()
    settings = ZenohSettings(listen=(endpoint,), lease=LEASE)
    async with Server(robot) as server, ServeBridge(server, settings=settings) as bridge:
        # local latency
        local = server.connect("local")
        command = Command.go_forward(0.2)
        local_latency = []
        for _ in range(SUBMITS):
            start = time.perf_counter()
            await local.submit(command)
            local_latency.append(executed[-1] - start)
        # remote latency
        executed.clear()
        process = await peer(endpoint, "remote", "latency", str(SUBMITS))
        out, _ = await process.communicate()
        stamps = json.loads(out)
        remote_latency = [e - s for s, e in zip(stamps, executed, strict=True)]
        floor_latency = await zenoh_floor(bridge, endpoint)
        # remote emergency exits
        stopped: list[float] = []
        robot.on_stop = lambda: stopped.append(time.perf_counter())
        process = await peer(endpoint, "panel", "exit", str(EXITS))
        out, _ = await process.communicate()
        exit_latency = [e - s for s, e in zip(json.loads(out), stopped, strict=True)]
        robot.on_stop = None
        # ten remote clients
        start_at = time.time() + 3.0
        loads = [
            await peer(endpoint, f"load-{n}", "load", str(LOAD_SECONDS), str(start_at))
            for n in range(LOAD_CLIENTS)
        ]
        counts = [int((await p.communicate())[0]) for p in loads]
        # disconnects
        gone: dict[str, float] = {}

        async def follow() -> None:
            async for record in server.subscribe():
                if isinstance(record, Notice) and record.event == "disconnect" and record.client:
                    gone[record.client] = time.perf_counter()

        follower = asyncio.ensure_future(follow())
        after: dict[str, list[float]] = {"kill": [], "stop": []}
        for trial in range(TRIALS):
            for how, sig in (("kill", signal.SIGKILL), ("stop", signal.SIGSTOP)):
                name = f"{how}-{trial}"
                process = await peer(endpoint, name, "idle")
                assert process.stdout is not None
                await process.stdout.readline()
                signalled = time.perf_counter()
                os.kill(process.pid, sig)
                while name not in gone:  # noqa: ASYNC110 (the notice comes from Zenoh)
                    await asyncio.sleep(0.001)
                after[how].append(gone[name] - signalled)
                with contextlib.suppress(ProcessLookupError):
                    process.kill()
                    os.kill(process.pid, signal.SIGCONT)
                await process.wait()
        follower.cancel()
        assert not bridge.remote
    return {
        "benchmark": "remote",
        "submits": SUBMITS,
        "local_us": us(local_latency),
        "remote_us": us(remote_latency),
        "zenoh_floor_us": us(floor_latency),
        "exit_trigger_to_stop_us": us(exit_latency),
        "commands_per_s_10_remote": sum(counts) / LOAD_SECONDS,
        "disconnect_after_kill_ms": statistics.median(after["kill"]) * 1e3,
        "disconnect_after_stop_ms": statistics.median(after["stop"]) * 1e3,
        "lease_ms": LEASE * 1e3,
    }


if __name__ == "__main__":
    logging.basicConfig(level=logging.ERROR)  # the disconnects are the point, not news
    emit(asyncio.run(main()))
