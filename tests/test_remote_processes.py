"""Remote clients in other processes, over real Zenoh sessions (peer mode,
tcp/127.0.0.1, no multicast, free ports): one killed with SIGKILL and one frozen
with SIGSTOP are disconnected and their pending commands refused; ten clients in
ten processes run experiment 1 to success.  How long the disconnects take is
``benchmarks.remote``'s business, not these tests'."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from test_remote import WAIT, free_endpoint, until

from commanding_sensors import Command, Outcome, Server, clock
from commanding_sensors.remote import ServeBridge, ZenohSettings
from commanding_sensors.server import ServerConfig
from commanding_sensors.testing import RecordingRobot
from commanding_sensors.tooling.serve import serve_experiment
from examples import experiment1

ROOT = Path(__file__).resolve().parent.parent
LEASE = 0.5  # s: short, so that a frozen client goes soon

# A remote client: connects, gets one command accepted, and on a line of input
# submits a second one and waits (for ever: the test kills or freezes it).
PEER = r"""
import asyncio, sys
from commanding_sensors import Command
from commanding_sensors.remote import RemoteServer, ZenohSettings

async def main(endpoint, lease):
    settings = ZenohSettings(connect=(endpoint,), lease=lease)
    async with RemoteServer(settings=settings, timeout=120) as remote:
        client = await remote.connect("peer", priority=2)
        print((await client.submit(Command.go_forward())).outcome.value, flush=True)
        await asyncio.to_thread(sys.stdin.readline)
        client.submit_nowait(Command.turn_left(30))
        print("submitted", flush=True)
        await asyncio.sleep(3600)

asyncio.run(main(sys.argv[1], float(sys.argv[2])))
"""


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP], ids=["killed", "frozen"])
async def test_a_remote_client_that_dies_or_freezes_is_disconnected(sig: signal.Signals) -> None:
    robot = RecordingRobot()
    endpoint = free_endpoint()
    settings = ZenohSettings(listen=(endpoint,), lease=LEASE)
    async with (
        Server(robot, ServerConfig(hold_timeout=WAIT)) as server,
        ServeBridge(server, settings=settings) as bridge,
    ):
        records = server.subscribe()
        peer = await asyncio.create_subprocess_exec(
            sys.executable, "-c", PEER, endpoint, str(LEASE),
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, cwd=ROOT,
        )  # fmt: skip
        assert peer.stdin is not None and peer.stdout is not None
        try:
            first = await asyncio.wait_for(peer.stdout.readline(), WAIT)
            assert first.strip() == b"accepted"
            assert server.control is not None and server.control.client == "peer"
            hold = server.hold()  # the peer's next command stays pending
            peer.stdin.write(b"go\n")
            await peer.stdin.drain()
            await until(lambda: server.pending_count == 1, "the peer's command pending")
            os.kill(peer.pid, sig)
            await until(lambda: "peer" not in bridge.remote, "the peer disconnected")
            hold.release()
            local = server.connect("local")
            assert (await local.submit(Command.stop())).outcome is Outcome.ACCEPTED
            assert server.control is not None and server.control.client == "local"
        finally:
            if peer.returncode is None:
                peer.kill()
                os.kill(peer.pid, signal.SIGCONT)
            await peer.wait()
        records.close()
        verdicts = [r async for r in records if r.kind == "verdict" and r.client == "peer"]
    assert [v.outcome for v in verdicts] == [Outcome.ACCEPTED, Outcome.REFUSED]
    assert verdicts[1].command == Command.turn_left(30)
    assert verdicts[1].reason == "its client disconnected"
    assert robot.executed == [Command.go_forward(), Command.stop()]


# Collision avoidance (client 1) and the navigator (client 2) of experiment 1,
# then eight more navigators: ten processes, one client each.
CLIENTS = [
    ["--experiment", "experiment1", "--client", "0"],
    ["--experiment", "experiment1", "--client", "1"],
    *[["--navigator", f"Navigator {n}"] for n in range(3, 11)],
]


def test_ten_remote_clients_in_ten_processes_run_experiment_1_to_success() -> None:
    """On virtual time, in lockstep with the remote reactors (the bridge waits
    for their reactions to each frame): as reproducible as a local run."""
    endpoint = free_endpoint()
    peers: list[subprocess.Popen[bytes]] = []
    guard: list[threading.Timer] = []

    async def ready(bridge: ServeBridge) -> None:
        task, loop = asyncio.current_task(), asyncio.get_running_loop()
        assert task is not None
        guard.append(threading.Timer(180, lambda: loop.call_soon_threadsafe(task.cancel)))
        guard[0].start()
        for n, args in enumerate(CLIENTS):
            command = [sys.executable, "-m", "examples.remote_client", "--connect", endpoint]
            # (plain Popen: they outlive this loop, and are waited for after it)
            peers.append(subprocess.Popen([*command, *args], cwd=ROOT, stdout=subprocess.DEVNULL))  # noqa: ASYNC220
            if n < 2:  # collision avoidance connects first, the navigator second
                await bridge.wait_for_clients(n + 1)
        await bridge.wait_for_clients(len(CLIENTS))

    try:
        result = clock.run(
            serve_experiment(
                experiment1.EXPERIMENT,
                ZenohSettings(listen=(endpoint,)),
                local_clients=False,
                on_ready=ready,
            )
        )
    finally:
        for timer in guard:
            timer.cancel()
        for peer in peers:
            try:
                peer.wait(timeout=WAIT)  # each leaves when the server goes
            except subprocess.TimeoutExpired:
                peer.kill()
                peer.wait()
    assert result is not None
    assert result.success, result.failures
    roster = result.trace.header.clients
    assert [c.name for c in roster[:2]] == ["Collision Avoidance", "Simple Navigation"]
    assert len(roster) == 10
    assert [p.returncode for p in peers] == [0] * 10


def test_serve_prints_where_it_listens_and_watch_shows_the_server() -> None:
    endpoint = free_endpoint()
    world = ROOT / "examples" / "worlds" / "hallway.toml"
    serve = subprocess.Popen(
        [sys.executable, "-m", "commanding_sensors", "serve", "--world", str(world),
         "--listen", endpoint],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert serve.stdout is not None
        first = serve.stdout.readline()
        assert first.startswith(f"serving commanding_sensors/sim on Zenoh at {endpoint}")
        shown = subprocess.run(
            [sys.executable, "-m", "commanding_sensors", "watch", "--connect", endpoint,
             "--count", "1"],
            cwd=ROOT, capture_output=True, text=True, timeout=WAIT,
        )  # fmt: skip
        assert shown.returncode == 0, shown.stderr
        assert "commanding-sensors server commanding_sensors/sim" in shown.stdout
        assert "control: nobody (idle)" in shown.stdout and "robot sim" in shown.stdout
    finally:
        serve.send_signal(signal.SIGINT)
        serve.communicate(timeout=WAIT)
    assert serve.returncode == 0


def test_listening_off_loopback_needs_an_explicit_option() -> None:
    refused = subprocess.run(
        [sys.executable, "-m", "commanding_sensors", "serve", "--experiment", "experiment1",
         "--listen", "tcp/0.0.0.0:7447"],
        cwd=ROOT, capture_output=True, text=True, timeout=WAIT,
    )  # fmt: skip
    assert refused.returncode == 2 and "--any-interface" in refused.stderr
