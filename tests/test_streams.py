"""Streams through the server (issue 16), in virtual time: twist_mux's own system
test scenarios, the teleop/navigator stream, client limits, and the example.

twist_mux's ``test/system_config.yaml`` in our terms (its priority 255 is the
highest, our 1 is; its timeout 0 never times out, our ``hold=math.inf`` neither):

======== ======= ======= ======== ==================================
input    topic   timeout priority here
======== ======= ======= ======== ==================================
input1   vel_1   0.7     5        priority 5, ``hold=0.7``
input2   vel_2   0.0     1        priority 9, ``hold=math.inf``
input3   vel_3   0.3     10       priority 2, ``hold=0.3``
lock_1   lock_1  0.5     255      ``server.lock(1, timeout=0.5)``
lock_2   lock_2  0.0     10       ``server.lock(2)`` (engaged by True)
======== ======= ======= ======== ==================================

Its ``system_blackbox.py`` publishes at a rate and reads ``cmd_vel_out``; here a
client submits at a rate and what the robot executes is the accepted verdicts.
"""

from __future__ import annotations

import asyncio
import math
import subprocess
import sys
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from commanding_sensors import Client, Command, Notice, Outcome, Server, Verdict
from commanding_sensors.server import ClientLimitExceeded, Lock
from commanding_sensors.testing import RecordingRobot
from examples import streams

ROOT = Path(__file__).resolve().parent.parent

INPUTS = {"input1": (5, 0.7), "input2": (9, math.inf), "input3": (2, 0.3)}
# Value (s) above every timeout: how long twist_mux's tearDown lets things settle.
TOPIC_TIMEOUT = 1.0
MESSAGE_TIMEOUT = 0.3


def twist(x: float = 0.0, r: float = 0.0) -> Command:
    return Command.velocity(x, r)


@dataclass
class Mux:
    """The server with twist_mux's inputs connected, what it executed, and the
    rate publishers (one task per input, cancelled by :meth:`stop`)."""

    server: Server
    robot: RecordingRobot
    inputs: dict[str, Client]
    tasks: asyncio.TaskGroup
    out: list[tuple[float, str, Command]] = field(default_factory=list)  # accepted
    verdicts: list[Verdict] = field(default_factory=list)
    notices: list[Notice] = field(default_factory=list)
    running: dict[str, asyncio.Task[None]] = field(default_factory=dict)

    def pub(self, name: str, command: Command, rate: float) -> None:
        """Submit ``command`` from ``name`` at ``rate`` Hz until :meth:`stop`."""
        self.stop(name)
        self.running[name] = self.tasks.create_task(self._publish(name, command, rate))

    def beat(self, lock: Lock, rate: float) -> None:
        """Renew ``lock`` at ``rate`` Hz until :meth:`stop` (a held dead-man button)."""
        self.stop("lock")
        self.running["lock"] = self.tasks.create_task(self._renew(lock, rate))

    def stop(self, name: str) -> None:
        task = self.running.pop(name, None)
        if task is not None:
            task.cancel()

    async def _publish(self, name: str, command: Command, rate: float) -> None:
        client = self.inputs[name]
        while True:
            self.verdicts.append(await client.submit(command))
            await asyncio.sleep(1 / rate)

    async def _renew(self, lock: Lock, rate: float) -> None:
        while True:
            lock.renew()
            await asyncio.sleep(1 / rate)

    def now(self) -> float:
        return asyncio.get_running_loop().time()

    def since(self, start: float) -> list[tuple[str, Command]]:
        return [(name, command) for t, name, command in self.out if t >= start]

    async def vel_cmd(self) -> tuple[str, Command] | None:
        """twist_mux's ``_vel_cmd``: what is executed within the next
        ``MESSAGE_TIMEOUT`` seconds (the last of it), ``None`` if nothing is."""
        start = self.now()
        await asyncio.sleep(MESSAGE_TIMEOUT)
        recent = self.since(start)
        return recent[-1] if recent else None


@asynccontextmanager
async def mux() -> AsyncIterator[Mux]:
    robot = RecordingRobot()
    async with Server(robot, deadman=None) as server, asyncio.TaskGroup() as tasks:
        inputs = {
            name: server.connect(name, priority=priority, hold=hold)
            for name, (priority, hold) in INPUTS.items()
        }
        m = Mux(server, robot, inputs, tasks)
        subscription = server.subscribe()

        async def listen() -> None:
            async for record in subscription:
                if isinstance(record, Notice):
                    m.notices.append(record)
                elif record.kind == "verdict" and record.outcome is Outcome.ACCEPTED:
                    m.out.append((record.decided_at, record.client, record.command))

        listener = tasks.create_task(listen())
        try:
            yield m
        finally:
            for name in list(m.running):
                m.stop(name)
            subscription.close()
            await listener


# ---------------------------------------------------------------------- twist_mux's tests


async def test_empty_nothing_is_executed_without_input() -> None:
    async with mux() as m:
        assert await m.vel_cmd() is None
        await asyncio.sleep(TOPIC_TIMEOUT)
    assert m.robot.executed == []


async def test_basic_a_single_input_passes_through() -> None:
    async with mux() as m:
        m.pub("input1", twist(0.5), rate=5)
        assert await m.vel_cmd() == ("input1", twist(0.5))
    assert all(v.outcome is Outcome.ACCEPTED for v in m.verdicts)


async def test_basic_with_priorities_override_and_fall_back_after_the_timeout() -> None:
    t1, t2, t0 = twist(0.5), twist(0.0, 1.0), twist(0.1)
    async with mux() as m:
        m.pub("input2", t0, rate=5)  # the lowest input, never timing out
        await asyncio.sleep(0.3)
        m.pub("input1", t1, rate=5)
        assert await m.vel_cmd() == ("input1", t1)
        # input3 has priority over input1 while it publishes.
        m.pub("input3", t2, rate=10)
        started = m.now()
        assert await m.vel_cmd() == ("input3", t2)
        await asyncio.sleep(0.7)
        during = m.since(started + 0.01)
        assert during and all(name == "input3" for name, _ in during)
        # Stop input3 and wait for its timeout (0.3 s): input1 comes back.
        m.stop("input3")
        last = max(t for t, name, _ in m.out if name == "input3")
        await asyncio.sleep(0.5)
        assert await m.vel_cmd() == ("input1", t1)
        first_back = min(t for t, name, _ in m.out if name == "input1" and t > last)
        assert first_back >= last + 0.3
    # The commands input3 masked were rejected, naming what input3 executed.
    held = [v for v in m.verdicts if v.client == "input1" and v.outcome is Outcome.REJECTED]
    assert held and all(v.executed is not None for v in held)
    assert {v.executed.client for v in held if v.executed is not None} == {"input3"}
    # Nothing of input2 or input1 ran while input3 held control.  (A hold counts
    # from its client's last *accepted* command, where twist_mux counts from the
    # last message: input1, masked for longer than its 0.7 s, has no hold left
    # when input3's ends, so input2 may run once before input1's next command.)
    first3 = min(t for t, name, _ in m.out if name == "input3")
    assert not any(first3 < t < last + 0.3 and name != "input3" for t, name, _ in m.out)


async def test_a_lock_masks_the_inputs_below_its_priority() -> None:
    async with mux() as m:
        lock_2 = m.server.lock(2, owner="lock_2")  # twist_mux's emergency_10
        m.pub("input1", twist(0.5), rate=5)
        assert await m.vel_cmd() is None
        m.pub("input3", twist(0.0, 1.0), rate=10)  # at the lock's priority: not masked
        assert await m.vel_cmd() == ("input3", twist(0.0, 1.0))
        m.stop("input3")
        lock_2.release()
        await asyncio.sleep(0.5)
        assert await m.vel_cmd() == ("input1", twist(0.5))
    refused = [v for v in m.verdicts if v.outcome is Outcome.REFUSED]
    assert refused and {v.client for v in refused} == {"input1"}
    assert {v.reason for v in refused} == {"locked at priority 2"}


async def test_a_heartbeat_lock_engages_on_silence_and_releases_on_renewal() -> None:
    async with mux() as m:
        lock_1 = m.server.lock(1, owner="lock_1", timeout=0.5)  # twist_mux's emergency_255
        m.pub("input1", twist(0.5), rate=5)
        assert await m.vel_cmd() is None  # never renewed yet: engaged
        m.beat(lock_1, rate=10)
        assert await m.vel_cmd() == ("input1", twist(0.5))
        m.stop("lock")  # silence: the dead-man button let go
        silent = m.now()
        await asyncio.sleep(0.55)  # past the lapse, renewed last at most 0.1 s before
        assert lock_1.engaged
        assert await m.vel_cmd() is None
        m.beat(lock_1, rate=10)
        assert await m.vel_cmd() == ("input1", twist(0.5))
    [engaged] = [n for n in m.notices if n.event == "lock" and n.time > silent]
    # renewed last within 0.1 s before the silence, engaged 0.5 s after that
    assert silent + 0.4 - 1e-9 <= engaged.time <= silent + 0.5 + 1e-9
    assert engaged.detail == "priority 1: not renewed within 0.5 s"


# ---------------------------------------------------------------------- the stream scenario


async def test_with_a_hold_no_navigator_command_runs_while_teleop_streams() -> None:
    run = await streams.run(hold=0.3)
    assert run.accepted("navigator", streams.TELEOP_FROM, streams.TELEOP_UNTIL) == 0
    assert run.accepted("teleop") == run.teleop_sent == 31
    assert run.switches == 2
    clients = [client for _, client in run.executed]
    assert clients[0] == clients[-1] == "navigator"
    back = next(t for t, c in run.executed if c == "navigator" and t > streams.TELEOP_UNTIL)
    assert back >= streams.TELEOP_UNTIL + 0.3 - 1e-9


async def test_without_a_hold_the_robot_shakes_between_the_two_streams() -> None:
    """Today's rule, for contrast: every navigator command between two teleop
    commands wins its decision."""
    run = await streams.run(hold=0.0)
    assert run.accepted("navigator", streams.TELEOP_FROM, streams.TELEOP_UNTIL) == 30
    assert run.accepted("teleop") == 31
    assert run.switches == 62


def test_the_example_runs_as_a_program() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "examples.streams"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    assert lines[0].startswith("hold 0 s:") and lines[0].endswith("switched 62 times")
    assert "(0 while teleop streams)" in lines[1] and lines[1].endswith("switched 2 times")


# ---------------------------------------------------------------------- through the server


async def hold_scenario(
    act: Callable[[Client], object], *, hold: float = 10.0
) -> tuple[Verdict, list[Notice]]:
    """teleop takes control with a long hold, ``act`` lets it go, and a navigator
    command is submitted; its verdict and the notices."""
    robot = RecordingRobot()
    async with Server(robot, deadman=None) as server, server.records() as records:
        teleop = server.connect("teleop", priority=1, hold=hold)
        nav = server.connect("nav", priority=9)
        assert (await teleop.submit(twist(0.2))).outcome is Outcome.ACCEPTED
        assert teleop.holding
        held = await nav.submit(twist(0.5))
        assert held.outcome is Outcome.REJECTED and held.executed is not None
        assert held.executed.client == "teleop" and held.reason.startswith("held by teleop")
        result = act(teleop)
        if asyncio.iscoroutine(result):
            await result
        assert not teleop.holding
        verdict = await nav.submit(twist(0.5))
    notices = []
    async for record in records:
        if isinstance(record, Notice):
            notices.append(record)
    return verdict, notices


async def test_release_ends_a_hold_at_once() -> None:
    verdict, notices = await hold_scenario(lambda teleop: teleop.release())
    assert verdict.outcome is Outcome.ACCEPTED
    assert [n.event for n in notices if n.event.startswith("hold")] == ["hold", "hold-end"]


async def test_stop_with_release_stops_then_hands_over() -> None:
    async def stop_and_release(teleop: Client) -> None:
        stop = await teleop.submit(Command.stop(), release=True)
        assert stop.outcome is Outcome.ACCEPTED

    verdict, _ = await hold_scenario(stop_and_release)
    assert verdict.outcome is Outcome.ACCEPTED


async def test_disconnecting_ends_a_hold() -> None:
    verdict, notices = await hold_scenario(lambda teleop: teleop.disconnect())
    assert verdict.outcome is Outcome.ACCEPTED
    assert [n.detail for n in notices if n.event == "hold-end"] == ["its client disconnected"]


async def test_a_hold_ends_on_time_with_nothing_else_happening() -> None:
    """The server's one timer announces the end at its very time, and is gone after."""
    async with Server(RecordingRobot(), deadman=None) as server, server.records() as records:
        teleop = server.connect("teleop", priority=1, hold=0.25)
        accepted = await teleop.submit(twist(0.2))
        await asyncio.sleep(1.0)
        assert not teleop.holding and server._timer is None
    ends = [
        r for r in [r async for r in records] if isinstance(r, Notice) and r.event == "hold-end"
    ]
    assert [n.time for n in ends] == [pytest.approx(accepted.decided_at + 0.25, abs=1e-9)]
    assert ends[0].detail == "no command accepted for 0.25 s"


async def test_the_server_wide_default_hold() -> None:
    async with Server(RecordingRobot(), deadman=None, default_hold=0.5) as server:
        teleop = server.connect("teleop", priority=1)
        nav = server.connect("nav", priority=9, hold=0)
        await teleop.submit(twist(0.2))
        assert teleop.hold == 0.5 and nav.hold == 0.0
        assert (await nav.submit(twist(0.5))).outcome is Outcome.REJECTED


async def test_an_emergency_exit_stops_the_robot_whatever_holds() -> None:
    robot = RecordingRobot()
    async with Server(robot, deadman=None) as server:
        teleop = server.connect("teleop", priority=1, hold=math.inf)
        await teleop.submit(twist(0.2))
        await server.emergency_exit("bumpers").trigger("hit")
        assert robot.stops >= 1
        assert (await teleop.submit(twist(0.2))).outcome is Outcome.REFUSED


async def test_client_limits_refuse_or_clamp_at_submit() -> None:
    robot = RecordingRobot()
    async with Server(robot, deadman=None) as server:
        nav = server.connect("nav", priority=9, max_speed=0.5, max_turn_rate=0.4)
        with pytest.raises(ClientLimitExceeded, match=r"linear = 0\.8: client 'nav'"):
            nav.submit_nowait(twist(0.8))
        plain = await nav.submit(twist(0.5, 0.4))
        teleop = server.connect("teleop", priority=1, max_speed=0.5, clamp=True)
        clamped = await teleop.submit(twist(0.9, -1.2))
    assert not plain.clamped and "clamped" not in plain.model_dump_json()
    assert clamped.clamped and clamped.command == twist(0.5, -1.2)
    assert '"clamped":true' in clamped.model_dump_json()
    assert Verdict.model_validate_json(clamped.model_dump_json()) == clamped
    assert robot.executed == [twist(0.5, 0.4), twist(0.5, -1.2)]
