"""The live Foxglove view (issue 15): a real run of experiment 1 in real time on the
real simulator, served by the Foxglove SDK's WebSocket server, watched by a real
WebSocket client (the ``websockets`` package) speaking Foxglove's protocol:
it subscribes to every advertised channel and must receive sonar scans (the
LaserScan and the record) and verdicts while the run goes on."""

from __future__ import annotations

import asyncio
import base64
import contextlib
import io
import json
import re
import socket
import struct
import typing
from collections import defaultdict
from typing import Any

import pytest
import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.typing import Subprotocol

from commanding_sensors.commands import Verdict
from commanding_sensors.robot import SONAR_COUNT, SonarScan
from commanding_sensors.tooling.mcap_trace import RECORD_PREFIX, TOPICS
from commanding_sensors.tooling.runner import run
from commanding_sensors.tooling.trace import AnyRecord
from examples.experiment1 import EXPERIMENT

KINDS = {model.model_fields["kind"].default for model in typing.get_args(AnyRecord)}
SUBPROTOCOL = "foxglove.sdk.v1"
"""The Foxglove SDK's WebSocket protocol (the Foxglove app's)."""
MESSAGE_DATA = 0x01
"""The opcode of a binary message: opcode, u32 subscription, u64 log time (ns)."""
WAIT = 120.0
"""s: a generous bound on any wait for real I/O on a busy machine."""


def _protobuf_class(schema: str, name: str) -> Any:
    """The message class of an advertised protobuf channel (its schema is a
    base64 FileDescriptorSet)."""
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


class Printed(io.StringIO):
    """The run's standard error; :attr:`url` is set once the run prints its URL
    (the run prints from the event loop's thread, so setting an event is safe)."""

    def __init__(self) -> None:
        super().__init__()
        self.url = ""
        self.printed = asyncio.Event()

    def write(self, text: str) -> int:
        found = re.search(r"ws://127\.0\.0\.1:\d+", text)
        if found is not None:
            self.url = found.group(0)
            self.printed.set()
        return super().write(text)


async def _watch(stderr: Printed, enough: dict[str, int]) -> dict[str, list[Any]]:
    """Connect to the URL the run prints, subscribe to everything, and collect
    the messages until each topic of ``enough`` has that many."""
    await stderr.printed.wait()
    got: dict[str, list[Any]] = defaultdict(list)
    async with websockets.connect(stderr.url, subprotocols=[Subprotocol(SUBPROTOCOL)]) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        topics: dict[int, dict[str, Any]] = {}
        async for frame in ws:
            if isinstance(frame, str):
                message = json.loads(frame)
                if message["op"] == "advertise":
                    fresh = {c["id"]: c for c in message["channels"] if c["id"] not in topics}
                    topics.update(fresh)
                    subscriptions = [{"id": i, "channelId": i} for i in fresh]
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
                continue
            opcode, subscription, log_time = struct.unpack_from("<BIQ", frame)
            assert opcode == MESSAGE_DATA
            channel = topics[subscription]
            got[channel["topic"]].append((log_time, channel, frame[13:]))
            if all(len(got[t]) >= n for t, n in enough.items()):
                return got
    raise AssertionError("the server closed the connection first")


def test_a_real_time_run_is_served_live_to_a_websocket_client() -> None:
    enough = {"/sonar": 3, f"{RECORD_PREFIX}sonar": 3, f"{RECORD_PREFIX}verdict": 3, "/log": 10}

    async def main() -> dict[str, list[Any]]:
        stderr = Printed()
        with contextlib.redirect_stderr(stderr):
            async with asyncio.timeout(WAIT), asyncio.TaskGroup() as tasks:
                running = tasks.create_task(
                    run(EXPERIMENT, seed=1, duration=20.0, realtime=True, foxglove_port=0)
                )
                got = await _watch(stderr, enough)
                running.cancel()  # seen enough: the run need not go on
        assert running.cancelled()
        assert "Foxglove live view: ws://127.0.0.1:" in stderr.getvalue()
        return got

    got = asyncio.run(main())
    assert {"/tf", "/sonar", "/log"} <= set(got) <= set(TOPICS) | {RECORD_PREFIX + k for k in KINDS}
    verdicts = [Verdict.model_validate_json(data) for _, _, data in got[f"{RECORD_PREFIX}verdict"]]
    scans = got[f"{RECORD_PREFIX}sonar"]
    sonar = [
        SonarScan.model_validate_json(data.replace(b"null", b"Infinity")) for _, _, data in scans
    ]
    assert all(len(s.ranges) == SONAR_COUNT for s in sonar)
    # the LaserScan, decoded with the schema the server advertised, in robot time
    log_time, channel, data = got["/sonar"][0]
    assert channel["schemaName"] == "foxglove.LaserScan" and channel["encoding"] == "protobuf"
    scan = _protobuf_class(channel["schema"], "foxglove.LaserScan").FromString(data)
    assert scan.frame_id == "robot" and len(scan.ranges) == SONAR_COUNT
    assert scan.timestamp.seconds * 10**9 + scan.timestamp.nanos == log_time
    # the log, in the paper's words: each verdict's line
    _, log, _ = got["/log"][0]
    line = _protobuf_class(log["schema"], "foxglove.Log")
    lines = {line.FromString(data).message for _, _, data in got["/log"]}
    # (a verdict's line follows it on /log: those before the last line seen are in)
    last = max(t for t, _, _ in got["/log"])
    assert {v.log_line() for v in verdicts if round(v.decided_at * 1e9) < last} <= lines
    assert any(line.startswith(("Accepted ", "Rejected ")) for line in lines)


@pytest.mark.parametrize("port", [0])
def test_the_live_server_stops_with_the_run(port: int) -> None:
    """After the run, nothing listens on the port any more."""

    async def main() -> str:
        stderr = Printed()
        with contextlib.redirect_stderr(stderr):
            await run(EXPERIMENT, seed=1, duration=1.0, realtime=True, foxglove_port=port)
        assert stderr.url
        return stderr.url

    url = asyncio.run(main())

    async def refused() -> None:
        """The SDK's ``stop`` returns before its listener is gone: a connection in
        that moment is accepted and dropped; soon after, none is accepted."""
        async with asyncio.timeout(WAIT):
            while True:
                try:
                    ws = await websockets.connect(url, subprotocols=[Subprotocol(SUBPROTOCOL)])
                except ConnectionRefusedError:
                    return
                except (OSError, websockets.InvalidMessage):
                    await asyncio.sleep(0.05)
                    continue
                await ws.close()
                raise AssertionError("a viewer could still connect after the run")

    asyncio.run(refused())


def test_a_taken_port_leaves_the_run_going_without_the_live_view() -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]

        async def main() -> tuple[str, Any]:
            stderr = Printed()
            with contextlib.redirect_stderr(stderr):
                result = await run(
                    EXPERIMENT, seed=1, duration=1.0, realtime=True, foxglove_port=port
                )
            return stderr.getvalue(), result

        printed, result = asyncio.run(main())
    assert f"Foxglove live view off (cannot serve on 127.0.0.1:{port}" in printed
    assert result.trace.complete and result.trace.of_kind("sonar")


def test_serve_live_is_fed_by_the_trace_stream_as_a_run_is() -> None:
    """``serve --live``: the served run's sonar and verdicts reach a WebSocket
    client while it runs (a real Zenoh session for the bridge, on loopback)."""
    pytest.importorskip("zenoh")
    from commanding_sensors.remote import ZenohSettings
    from commanding_sensors.tooling.serve import serve_experiment

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{probe.getsockname()[1]}"
    enough = {f"{RECORD_PREFIX}sonar": 3, f"{RECORD_PREFIX}verdict": 3, "/sonar": 3}

    async def main() -> dict[str, list[Any]]:
        stderr = Printed()
        with contextlib.redirect_stderr(stderr):
            async with asyncio.timeout(WAIT), asyncio.TaskGroup() as tasks:
                serving = tasks.create_task(
                    serve_experiment(
                        EXPERIMENT,
                        ZenohSettings(listen=(endpoint,)),
                        duration=20.0,
                        trace=False,
                        live_port=0,
                    )
                )
                got = await _watch(stderr, enough)
                serving.cancel()
        return got

    got = asyncio.run(main())
    verdicts = [Verdict.model_validate_json(data) for _, _, data in got[f"{RECORD_PREFIX}verdict"]]
    assert verdicts and all(v.client for v in verdicts)
    assert all(len(SonarScan.model_validate_json(d.replace(b"null", b"Infinity")).ranges)
               == SONAR_COUNT for _, _, d in got[f"{RECORD_PREFIX}sonar"])  # fmt: skip
