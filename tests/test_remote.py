"""The server on Zenoh, with real Zenoh sessions in one process: peer mode over
tcp/127.0.0.1, no multicast, explicit endpoints on free ports (the real-time loop).
Clients in other processes (killed, frozen, ten of them): test_remote_processes."""

from __future__ import annotations

import asyncio
import io
import socket
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from typing import TypeVar

import pytest
import zenoh

from commanding_sensors import Command, Outcome, SensorHub, Server
from commanding_sensors.clients import CollisionAvoidance, Navigator
from commanding_sensors.commands import CommandName
from commanding_sensors.description import load_description
from commanding_sensors.frames import Frame
from commanding_sensors.remote import (
    SESSION_EXIT,
    RemoteHub,
    RemoteRefused,
    RemoteServer,
    ServeBridge,
    ZenohSettings,
)
from commanding_sensors.remote.watch import render, watch
from commanding_sensors.remote.wire import (
    Keys,
    Submit,
    WireError,
    decode,
    decode_reply,
    encode,
    encode_submit,
)
from commanding_sensors.server import Notice, ServerConfig
from commanding_sensors.sim import SimulatedRobot, World
from commanding_sensors.testing import RecordingRobot
from examples import experiment1

T = TypeVar("T")
WAIT = 30.0  # s: generous, for real I/O on a busy machine


def free_endpoint() -> str:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{probe.getsockname()[1]}"


async def until(condition: Callable[[], bool], what: str) -> None:
    """Wait (generously) until ``condition()`` holds."""
    async with asyncio.timeout(WAIT):
        while not condition():  # noqa: ASYNC110 (state set by other threads and processes)
            await asyncio.sleep(0.005)


@asynccontextmanager
async def served(
    robot: RecordingRobot, config: ServerConfig | None = None
) -> AsyncIterator[tuple[Server, ServeBridge, RemoteServer]]:
    """A server on Zenoh and a remote server connected to it."""
    endpoint = free_endpoint()
    async with (
        Server(robot, config) as server,
        ServeBridge(server, settings=ZenohSettings(listen=(endpoint,))) as bridge,
        RemoteServer(settings=ZenohSettings(connect=(endpoint,))) as remote,
    ):
        yield server, bridge, remote


async def raw_query(remote: RemoteServer, payload: bytes) -> bytes:
    """A request as any peer could send it, bypassing RemoteServer's checks."""
    loop = asyncio.get_running_loop()
    got: asyncio.Future[bytes] = loop.create_future()

    def settle(data: bytes) -> None:
        if not got.done():
            got.set_result(data)

    def replied(reply: zenoh.Reply) -> None:
        assert reply.ok is not None
        loop.call_soon_threadsafe(settle, reply.ok.payload.to_bytes())

    remote.session.get(
        remote.keys.rpc, zenoh.handlers.Callback(replied), payload=payload, timeout=WAIT
    )
    return await asyncio.wait_for(got, WAIT)


async def in_one_decision(server: Server, *submits: Callable[[], Awaitable[T]]) -> list[T]:
    """Run the submissions while a hold keeps the arbiter from deciding, so that
    all of them are pending together when it decides."""
    hold = server.hold()
    tasks = [asyncio.ensure_future(submit()) for submit in submits]
    await until(lambda: server.pending_count == len(submits), "all pending")
    hold.release()
    return list(await asyncio.gather(*tasks))


async def test_a_remote_submit_gets_the_same_verdict_as_a_local_one() -> None:
    robot = RecordingRobot()
    async with served(robot) as (server, bridge, remote):
        teleop = await remote.connect("teleop", priority=3)
        verdict = await teleop.submit(Command.go_forward(0.2))
        assert verdict.outcome is Outcome.ACCEPTED
        assert (verdict.client, verdict.client_id, verdict.priority) == ("teleop", teleop.id, 3)
        assert robot.executed == [Command.go_forward(0.2)]
        assert server.client("teleop").accepted == 1
        assert bridge.remote.keys() == {"teleop"}
        await until(lambda: remote.control is not None, "the status")
        assert remote.control is not None and remote.control.client == "teleop"


@pytest.mark.parametrize(
    ("priority", "frame", "release"), [(None, None, False), (1, 7, True), (10, 0, False)]
)
def test_the_quick_submit_encoding_is_the_submit_the_server_validates(
    priority: int | None, frame: int | None, release: bool
) -> None:
    for command in (Command.go_forward(0.2), Command.velocity(-0.1, 0.5, ttl=2.0), Command.stop()):
        payload = encode_submit('na"me', "ab-1", command, priority, frame, release)
        expected = Submit(
            client='na"me', submission="ab-1", command=command, priority=priority,
            frame=frame, release=release,
        )  # fmt: skip
        assert decode(Submit, payload, "submit") == expected


async def test_remote_history_and_subscriptions_see_every_record_in_order() -> None:
    robot = RecordingRobot()
    async with served(robot) as (server, _, remote):
        teleop = await remote.connect("teleop")
        for speed in (0.1, 0.2):  # no subscription: decisions kept undecoded
            await teleop.submit(Command.go_forward(speed))
        stream = remote.subscribe()
        await until(lambda: len(remote.history) == 2, "the first decisions")
        await teleop.submit(Command.go_forward(0.3))
        await until(lambda: len(remote.history) == 3, "the third decision")
        assert [d.id for d in remote.history] == [d.id for d in server.history]
        seen = [await anext(stream), await anext(stream)]
        assert [r.kind for r in seen] == ["verdict", "decision"]
        with pytest.raises(WireError, match=r"priority: .* got 11"):
            teleop.submit_nowait(Command.stop(), priority=11)
        stream.close()


async def test_a_remote_client_contests_priority_with_a_local_one() -> None:
    robot = RecordingRobot()
    async with served(robot, ServerConfig(hold_timeout=WAIT)) as (server, _, remote):
        local = server.connect("local navigator", priority=9)
        teleop = await remote.connect("teleop", priority=2)
        won, lost = await in_one_decision(
            server,
            lambda: teleop.submit(Command.turn_left(20)),
            lambda: local.submit(Command.go_forward()),
        )
        assert won.outcome is Outcome.ACCEPTED and lost.outcome is Outcome.REJECTED
        assert lost.executed is not None and lost.executed.client == "teleop"
        # and the other way round: the local client outranks the remote one
        await teleop.set_priority(10)
        remote_loses, local_wins = await in_one_decision(
            server,
            lambda: teleop.submit(Command.go_forward()),
            lambda: local.submit(Command.stop(), priority=1),
        )
        assert local_wins.outcome is Outcome.ACCEPTED
        assert remote_loses.outcome is Outcome.REJECTED and remote_loses.priority == 10
        assert robot.executed == [Command.turn_left(20), Command.stop()]


async def test_unknown_clients_and_malformed_payloads_are_refused_not_raised() -> None:
    robot = RecordingRobot()
    async with served(robot) as (server, bridge, remote):
        garbage = decode_reply(await raw_query(remote, b"\xff not json"))
        assert garbage.kind == "refusal" and "request" in garbage.reason
        bad_field = decode_reply(
            await raw_query(
                remote,
                b'{"op": "submit", "client": "x", "submission": "1", '
                b'"command": {"name": "GO-FRWD", "speed": -1}}',
            )
        )
        assert bad_field.kind == "refusal" and "command.speed" in bad_field.reason
        stranger = Submit(client="stranger", submission="1", command=Command.go_forward())
        unknown = decode_reply(await raw_query(remote, encode(stranger)))
        assert unknown.kind == "refusal" and "unknown client 'stranger'" in unknown.reason
        # a name without a liveliness token cannot connect
        no_token = decode_reply(await raw_query(remote, b'{"op": "connect", "client": "ghost"}'))
        assert no_token.kind == "refusal" and "liveliness token" in no_token.reason
        remote.session.put(remote.keys.submit, b'{"op": "submit"}')  # published: no answer
        await until(lambda: bridge.refusals >= 5, "the published one refused")
        teleop = await remote.connect("teleop")
        with pytest.raises(RemoteRefused, match="at most 1 m/s"):
            await teleop.submit(Command.go_forward(5.0))
        with pytest.raises(RemoteRefused, match="already connected"):
            await remote.connect("teleop")
        assert bridge.refusals >= 6 and server.running
        assert robot.executed == []
        assert (await teleop.submit(Command.stop())).outcome is Outcome.ACCEPTED


async def test_a_submission_sent_twice_is_executed_once() -> None:
    robot = RecordingRobot()
    async with served(robot) as (_, _, remote):
        await remote.connect("teleop")
        again = encode(Submit(client="teleop", submission="s-1", command=Command.go_forward()))
        first = decode_reply(await raw_query(remote, again))
        second = decode_reply(await raw_query(remote, again))
        assert first.kind == second.kind == "verdict"
        assert first == second
        assert robot.executed == [Command.go_forward()]


async def test_an_unanswered_submission_is_sent_again_and_still_executed_once() -> None:
    robot = RecordingRobot(delay=1.0)  # each execute outlasts the client's timeout
    endpoint = free_endpoint()
    async with (
        Server(robot) as server,
        ServeBridge(server, settings=ZenohSettings(listen=(endpoint,))) as bridge,
        RemoteServer(
            settings=ZenohSettings(connect=(endpoint,)), timeout=0.2, retries=50
        ) as remote,
    ):
        teleop = await remote.connect("teleop")
        verdict = await teleop.submit(Command.go_forward())
        assert verdict.outcome is Outcome.ACCEPTED
        assert bridge.duplicates >= 1
        assert robot.executed == [Command.go_forward()]


async def test_a_remote_emergency_exit_stops_the_robot() -> None:
    robot = RecordingRobot()
    async with served(robot) as (server, _, remote):
        teleop = await remote.connect("teleop")
        local = server.connect("local")
        assert (await teleop.submit(Command.go_forward())).outcome is Outcome.ACCEPTED
        stops = robot.stops
        panel = remote.emergency_exit("panel")
        await panel.trigger("red button")
        assert robot.stops == stops + 1 and server.emergency
        assert panel.triggered and panel.count == 1
        assert (await teleop.submit(Command.go_forward())).outcome is Outcome.REFUSED
        assert (await local.submit(Command.go_forward())).outcome is Outcome.REFUSED
        await panel.release()
        assert not server.emergency
        assert (await teleop.submit(Command.go_forward())).outcome is Outcome.ACCEPTED


async def test_a_client_that_leaves_is_disconnected_and_control_passes_on() -> None:
    robot = RecordingRobot()
    async with served(robot) as (server, bridge, remote):
        records = server.subscribe()
        teleop = await remote.connect("teleop", priority=2)
        await teleop.submit(Command.go_forward())
        assert server.control is not None and server.control.client == "teleop"
        teleop.disconnect()  # its liveliness token goes
        await until(lambda: "teleop" not in bridge.remote, "the disconnect")
        local = server.connect("local")
        await local.submit(Command.go_forward())
        assert server.control is not None and server.control.client == "local"
        records.close()
        notices = [r async for r in records if isinstance(r, Notice)]
        assert ("disconnect", "teleop") in [(n.event, n.client) for n in notices]


async def test_losing_the_zenoh_session_stops_the_robot_and_keeps_it_stopped() -> None:
    robot = RecordingRobot()
    async with served(robot) as (server, bridge, remote):
        teleop = await remote.connect("teleop")
        local = server.connect("local")
        await teleop.submit(Command.go_forward())
        stops = robot.stops
        bridge.session.close()  # the session ends under the bridge
        await until(lambda: server.emergency_exit(SESSION_EXIT).triggered, "the exit")
        assert bridge.lost and robot.stops > stops
        await until(lambda: not bridge.remote, "the disconnects")
        assert (await local.submit(Command.go_forward())).outcome is Outcome.REFUSED
        assert (await local.submit(Command.stop())).outcome is Outcome.ACCEPTED


async def test_remote_reactors_run_unchanged_on_the_published_frames() -> None:
    world = World.from_toml(experiment1.WORLD)
    endpoint = free_endpoint()
    async with (
        SimulatedRobot(world, seed=1, realtime=True) as robot,
        Server(robot) as server,
        SensorHub(server) as hub,
        ServeBridge(server, hub=hub, settings=ZenohSettings(listen=(endpoint,))) as bridge,
        RemoteServer(settings=ZenohSettings(connect=(endpoint,))) as remote,
        RemoteHub(remote) as remote_hub,
    ):
        records = remote.subscribe()
        attached = await remote_hub.attach(Navigator())
        assert bridge.remote["Simple Navigation"].reactor
        async with asyncio.timeout(WAIT):
            async for record in records:
                if record.kind == "verdict" and record.command == Command.go_forward(0.3):
                    assert record.outcome is Outcome.ACCEPTED
                    break
        assert remote_hub.frames > 0 and attached.client.connected
        assert robot.true_pose.x >= world.start.x


class CliffWatcher:
    """A remote reactor that only notes the cliff readings of the frames it gets."""

    name, priority = "cliff watcher", 10

    def __init__(self) -> None:
        self.seen: list[tuple[bool, ...] | None] = []

    def react(self, frame: Frame) -> Command | None:
        self.seen.append(frame.cliffs.seen if frame.cliffs is not None else None)
        return None


async def test_a_remote_collision_avoidance_sees_the_cliffs_and_backs_away() -> None:
    create2 = load_description("create2")
    landing = {
        "name": "landing",
        "start": {"x": 1.0, "y": 1.5},
        "rooms": [{"min": [0.0, 0.0], "max": [6.0, 3.0]}],
        "cliffs": [{"min": [3.0, 0.0], "max": [4.0, 3.0], "label": "stairs down"}],
    }
    endpoint = free_endpoint()
    async with (
        SimulatedRobot(World.from_dict(landing), realtime=True, description=create2) as robot,
        Server(robot) as server,
        SensorHub(server) as hub,
        ServeBridge(server, hub=hub, settings=ZenohSettings(listen=(endpoint,))),
        RemoteServer(settings=ZenohSettings(connect=(endpoint,))) as remote,
        RemoteHub(remote) as remote_hub,
    ):
        robot.place(3.0 - 0.15, 1.5, 0.0)  # facing the stairs at their edge
        records = remote.subscribe()
        watcher = CliffWatcher()
        await remote_hub.attach(watcher)
        await remote_hub.attach(CollisionAvoidance(description=create2))
        async with asyncio.timeout(WAIT):
            async for record in records:
                if (
                    record.kind == "verdict"
                    and record.client == "Collision Avoidance"
                    and record.command.name is not CommandName.RESET  # (its first)
                ):
                    assert record.command.name is CommandName.GO_BKWD  # away from the edge
                    break
        assert (False, True, True, False) in watcher.seen  # the front two see the drop


async def test_the_watch_view_shows_who_has_control_and_the_decisions() -> None:
    robot = RecordingRobot()
    async with served(robot) as (server, _, remote):
        teleop = await remote.connect("teleop", priority=3)
        server.connect("local", priority=7)
        await teleop.submit(Command.go_forward())
        await until(lambda: remote.status is not None and remote.control is not None, "status")
        screen = io.StringIO()
        await watch(remote, count=1, out=screen)
        text = screen.getvalue()
        assert f"control: client {teleop.id} (teleop)" in text
        assert "teleop" in text and "remote" in text and "local" in text
        await remote.snapshot()
        assert "GO-FRWD(speed=0.3) from 1 (teleop) accepted" in render(
            "p", remote.status, remote.history, []
        )


def test_prefixes_and_listening_off_loopback_are_checked() -> None:
    with pytest.raises(ValueError, match="prefix"):
        Keys("a/*/b")
    with pytest.raises(ValueError, match="any_interface"):
        ZenohSettings(listen=("tcp/0.0.0.0:7447",))
    assert ZenohSettings(listen=("tcp/0.0.0.0:7447",), any_interface=True).listen
