"""The stream settings across Zenoh (issue 16's holds, heartbeat locks and
per-client limits, for remote clients): real Zenoh sessions in one process, peer
mode over tcp/127.0.0.1, free ports, the real-time loop, as in test_remote.
Nothing here asserts on wall-clock time: a hold that must outlast the test is
set far longer than it (``WAIT``), and one that must lapse is waited for."""

from __future__ import annotations

import asyncio
import io
import math
import re

import pytest
from test_remote import WAIT, free_endpoint, raw_query, served, until

from commanding_sensors import Command, Outcome
from commanding_sensors.remote import (
    RemoteLimitExceeded,
    RemoteLockError,
    RemoteRefused,
    RemoteServer,
    ServeBridge,
    WireError,
    ZenohSettings,
)
from commanding_sensors.remote.watch import render, watch
from commanding_sensors.remote.wire import decode_reply
from commanding_sensors.robot import CommandOutOfLimits
from commanding_sensors.server import ClientLimitExceeded, LockError, Notice
from commanding_sensors.testing import RecordingRobot
from commanding_sensors.tooling.serve import serve_experiment, world_experiment
from examples import experiment1

TELEOP = Command.go_forward(0.2)
NAVIGATE = Command.go_forward(0.5)


async def test_a_remote_client_with_a_hold_masks_a_local_lower_one_while_it_streams() -> None:
    robot = RecordingRobot()
    async with served(robot) as (server, bridge, remote):
        records = server.subscribe()
        navigator = server.connect("navigator", priority=9)
        teleop = await remote.connect("teleop", priority=1, hold=WAIT)
        assert (teleop.hold, server.client("teleop").hold) == (WAIT, WAIT)
        assert (await navigator.submit(NAVIGATE)).outcome is Outcome.ACCEPTED
        for _ in range(5):  # teleop streams; the navigator keeps trying in between
            assert (await teleop.submit(TELEOP)).outcome is Outcome.ACCEPTED
            lost = await navigator.submit(NAVIGATE)
            assert lost.outcome is Outcome.REJECTED
            assert lost.executed is not None and lost.executed.client == "teleop"
        assert robot.executed == [NAVIGATE] + [TELEOP] * 5  # one switch, none back
        await until(lambda: teleop.holding, "the status naming the hold")
        screen = io.StringIO()
        await watch(remote, count=1, out=screen)
        assert f"{WAIT:g} s active" in screen.getvalue()

        # STOP with release: teleop stops the robot and hands over
        stopped = await teleop.submit(Command.stop(), release=True)
        assert stopped.outcome is Outcome.ACCEPTED
        assert (await navigator.submit(NAVIGATE)).outcome is Outcome.ACCEPTED
        await until(lambda: not teleop.holding, "the status after the release")
        assert server.control is not None and server.control.client == "navigator"

        # release() alone does the same
        assert (await teleop.submit(TELEOP)).outcome is Outcome.ACCEPTED
        assert (await navigator.submit(NAVIGATE)).outcome is Outcome.REJECTED
        await teleop.release()
        assert (await navigator.submit(NAVIGATE)).outcome is Outcome.ACCEPTED
        assert robot.executed[-4:] == [Command.stop(), NAVIGATE, TELEOP, NAVIGATE]
        records.close()
        holds = [(r.event, r.client) for r in [r async for r in records] if isinstance(r, Notice)]
        assert holds.count(("hold", "teleop")) == 2 and holds.count(("hold-end", "teleop")) == 2
        assert bridge.refusals == 0


async def test_a_remote_hold_lapses_and_the_lower_client_wins_again() -> None:
    robot = RecordingRobot()
    async with served(robot) as (server, _, remote):
        records = server.subscribe()
        navigator = server.connect("navigator", priority=9)
        teleop = await remote.connect("teleop", priority=1, hold=0.2)
        assert (await teleop.submit(TELEOP)).outcome is Outcome.ACCEPTED
        # teleop goes quiet: its hold lapses, and the navigator's next command wins
        async with asyncio.timeout(WAIT):
            async for record in records:
                if isinstance(record, Notice) and record.event == "hold-end":
                    assert record.client == "teleop" and "no command accepted" in record.detail
                    break
        assert (await navigator.submit(NAVIGATE)).outcome is Outcome.ACCEPTED
        assert robot.executed == [TELEOP, NAVIGATE]
        await until(lambda: not teleop.holding, "the status after the lapse")
        records.close()


async def test_remote_limits_clamp_or_refuse_as_local_ones_do() -> None:
    robot = RecordingRobot()
    async with served(robot) as (server, bridge, remote):
        gentle = await remote.connect("gentle", max_speed=0.5, max_turn_rate=0.4, clamp=True)
        assert (gentle.max_speed, gentle.max_turn_rate, gentle.clamp) == (0.5, 0.4, True)
        clamped = await gentle.submit(Command.velocity(-0.8, 1.0))
        assert clamped.outcome is Outcome.ACCEPTED and clamped.clamped
        assert clamped.command == Command.velocity(-0.5, 0.4)
        assert robot.executed == [Command.velocity(-0.5, 0.4)]
        within = await gentle.submit(Command.go_forward(0.3))
        assert within.outcome is Outcome.ACCEPTED and not within.clamped

        strict = await remote.connect("strict", max_speed=0.5)
        with pytest.raises(ClientLimitExceeded) as remotely:
            await strict.submit(Command.go_forward(0.8))
        local = server.connect("local", max_speed=0.5)
        with pytest.raises(ClientLimitExceeded) as locally:
            local.submit_nowait(Command.go_forward(0.8))
        assert isinstance(remotely.value, RemoteLimitExceeded)  # a RemoteRefused too
        assert str(remotely.value) == str(locally.value).replace("'local'", "'strict'")
        # beyond the robot's own limits: the local class too, its message word for word
        free = await remote.connect("free")
        with pytest.raises(CommandOutOfLimits, match="at most 1 m/s") as beyond:
            await free.submit(Command.go_forward(5.0))
        assert not isinstance(beyond.value, ClientLimitExceeded)
        assert robot.executed == [Command.velocity(-0.5, 0.4), Command.go_forward(0.3)]
        assert bridge.refusals == 2 and server.running


async def test_bad_stream_settings_are_refused_at_the_client_and_at_the_bridge() -> None:
    robot = RecordingRobot()
    async with served(robot) as (server, bridge, remote):
        with pytest.raises(WireError, match=r"field hold: .*greater than or equal to 0 .*-1\.0"):
            await remote.connect("teleop", hold=-1.0)
        with pytest.raises(WireError, match=r"field max_speed: .*'fast'"):
            await remote.connect("teleop", max_speed="fast")  # type: ignore[arg-type]
        with pytest.raises(WireError, match=r"field max_turn_rate: .*greater than 0 .*0\.0"):
            await remote.connect("teleop", max_turn_rate=0.0)
        with pytest.raises(WireError, match=r"field clamp: .*'yes'"):
            await remote.connect("teleop", clamp="yes")  # type: ignore[arg-type]
        assert bridge.refusals == 0  # nothing was sent
        # a peer that sends them anyway: refused at the bridge, naming field and value
        for payload, named in (
            (b'{"op": "connect", "client": "x", "hold": -1}', r"connect.hold.*\(got -1\)"),
            (b'{"op": "connect", "client": "x", "max_speed": NaN}', r"connect.max_speed.*nan"),
            (b'{"op": "connect", "client": "x", "clamp": "yes"}', r"connect.clamp.*'yes'"),
        ):
            refusal = decode_reply(await raw_query(remote, payload))
            assert refusal.kind == "refusal"
            assert re.search(named, refusal.reason), refusal.reason
        assert bridge.refusals == 3 and not server.clients
        # and the server's own default hold when none is given
        teleop = await remote.connect("teleop")
        assert teleop.hold == server.client("teleop").hold == 0.0
        forever = await remote.connect("panel", hold=math.inf)
        assert forever.hold == math.inf
        assert "until released" in render("p", bridge.status(), [], [])


async def test_a_remote_heartbeat_lock_engages_on_silence_and_renew_releases_it() -> None:
    robot = RecordingRobot()
    async with served(robot) as (server, bridge, remote):
        local = server.connect("local", priority=5)
        joystick = await remote.connect("joystick", priority=2)
        deadman = await joystick.lock(3, timeout=WAIT)
        assert deadman.engaged and deadman.timeout == WAIT and deadman.owner == "joystick"
        assert server.lock_priority == 3
        assert (await local.submit(NAVIGATE)).outcome is Outcome.REFUSED
        assert (await joystick.submit(TELEOP)).outcome is Outcome.ACCEPTED  # above the lock
        await deadman.renew()  # the button held: released for the next WAIT seconds
        assert not deadman.engaged and server.lock_priority is None
        assert (await local.submit(NAVIGATE)).outcome is Outcome.ACCEPTED

        # a plain lock: engaged until released; it has no heartbeat to renew
        plain = await remote.lock(4, "joystick")
        assert plain.engaged and plain.timeout is None and server.lock_priority == 4
        with pytest.raises(LockError, match="no timeout to renew"):
            await plain.renew()
        async with plain:
            assert (await local.submit(NAVIGATE)).outcome is Outcome.REFUSED
        assert plain.released and server.lock_priority is None
        with pytest.raises(RemoteLockError, match="holds no lock"):
            await plain.renew()

        # only its owner's name, connected from here, may lock
        with pytest.raises(RemoteRefused, match="unknown client 'stranger'"):
            await remote.lock(1, "stranger")

        # the owner goes: its plain locks go with it; its heartbeat locks stay, and
        # one not renewed (as nobody can renew it now) is engaged
        beat = await joystick.lock(4, timeout=0.2)
        left = await joystick.lock(2)
        assert beat.engaged and server.lock_priority == 2
        joystick.disconnect()
        await until(lambda: "joystick" not in bridge.remote, "the disconnect")
        assert server.lock_priority == 4
        assert (await local.submit(NAVIGATE)).outcome is Outcome.REFUSED
        # back again, the same name asking for the same lock gets it back
        joystick = await remote.connect("joystick", priority=2)
        again = await joystick.lock(4, timeout=0.2)
        assert again.id == beat.id and again.id != left.id
        await again.release()
        assert again.released
        assert (await local.submit(NAVIGATE)).outcome is Outcome.ACCEPTED
        await (await joystick.lock(3, timeout=WAIT)).release()  # the deadman's, taken back
        assert not bridge._locks


async def test_serve_gives_its_default_hold_to_remote_clients_connected_without_one() -> None:
    endpoint = free_endpoint()
    holds: list[tuple[float, float]] = []

    async def ready(bridge: ServeBridge) -> None:
        async with RemoteServer(settings=ZenohSettings(connect=(endpoint,))) as remote:
            default = await remote.connect("default")
            own = await remote.connect("own", hold=0.0)
            holds.append((default.hold, own.hold))

    result = await serve_experiment(
        world_experiment(experiment1.WORLD),
        ZenohSettings(listen=(endpoint,)),
        duration=0.1,
        trace=False,
        on_ready=ready,
        default_hold=0.5,
    )
    assert result is None and holds == [(0.5, 0.0)]
