"""Behaviours with a lifecycle: the hooks the sensing hub calls (attach, detach,
whatever ends a client), the status, a plain reactor without either, the
supervisor telling the clients it drops, and the paper's clients' decisions as
pure pieces (collision avoidance's, the door finder's phases, the goal seeker's
status), on the real server and hub."""

from __future__ import annotations

import asyncio
import math

import pytest

from commanding_sensors import Client, Command, CommandName, Reactor, Server, clock
from commanding_sensors.clients import (
    TRANSITIONS,
    AvoidanceConfig,
    Door,
    DoorFinder,
    DoorPhase,
    GoalSeeker,
    Halt,
    Navigator,
    Phase,
    Supervisor,
    centring_turn,
    contact_response,
    either_turn,
    shift_return,
)
from commanding_sensors.frames import Behaviour, Frame, Status, status_of
from commanding_sensors.robot import Motion, Pose, RobotState
from commanding_sensors.sensing import SensorHub
from commanding_sensors.testing import RecordingRobot


class Recorder(Behaviour):
    """A user's client with every hook: it records when each is called."""

    def __init__(self, name: str = "recorder", priority: int = 5, hub: SensorHub | None = None):
        self.name = name
        self.priority = priority
        self.hub = hub
        self.events: list[str] = []
        self.connected_at_attach: bool | None = None

    def on_attach(self) -> None:
        self.events.append("attach")
        if self.hub is not None:
            self.connected_at_attach = any(c.name == self.name for c in self.hub.server.clients)

    def on_detach(self) -> None:
        self.events.append("detach")

    def react(self, frame: Frame) -> Command | None:
        if self.events[-1] != "react":
            self.events.append("react")
        return None


class Plain:
    """The README's kind of client: a name, a priority, react; nothing else."""

    def __init__(self) -> None:
        self.name = "plain"
        self.priority = 7
        self.frames = 0

    def react(self, frame: Frame) -> Command | None:
        self.frames += 1
        return None


# -- the hooks, through the real hub ----------------------------------------------


def test_attach_is_called_before_the_client_connects_and_detach_once() -> None:
    async def body() -> tuple[Recorder, bool]:
        async with Server(RecordingRobot()) as server, SensorHub(server) as hub:
            recorder = Recorder(hub=hub)
            attached = hub.attach(recorder)
            await asyncio.sleep(0.5)
            attached.detach()
            attached.detach()  # twice: still told once
            await asyncio.sleep(0.5)
            gone = all(c.name != "recorder" for c in server.clients)
            return recorder, gone and attached.detached

    recorder, gone = clock.run(body())
    assert recorder.events == ["attach", "react", "detach"]  # no frame after detach
    assert recorder.connected_at_attach is False
    assert gone


def test_closing_the_hub_detaches_every_client() -> None:
    async def body() -> tuple[Recorder, Recorder]:
        async with Server(RecordingRobot()) as server:
            async with SensorHub(server) as hub:
                ran, new = Recorder("ran"), Recorder("new")
                hub.attach(ran)
                await asyncio.sleep(0.3)
                hub.attach(new)  # its task has not run yet when the hub closes
            return ran, new

    ran, new = clock.run(body())
    assert ran.events == ["attach", "react", "detach"]
    assert new.events == ["attach", "detach"]


def test_a_client_that_crashes_or_is_disconnected_is_told() -> None:
    class Crashing(Recorder):
        def react(self, frame: Frame) -> Command | None:
            super().react(frame)
            raise RuntimeError("a bug in a user's client")

    async def body() -> tuple[Recorder, Recorder, bool]:
        async with Server(RecordingRobot()) as server, SensorHub(server) as hub:
            crashing, dropped = Crashing("crashing"), Recorder("dropped")
            hub.attach(crashing)
            attached = hub.attach(dropped)
            await asyncio.sleep(0.3)
            server.client("dropped").disconnect()  # by the server's side, not detach()
            await asyncio.sleep(0.3)
            return crashing, dropped, attached.detached

    crashing, dropped, detached = clock.run(body())
    assert crashing.events == ["attach", "react", "detach"]
    assert dropped.events == ["attach", "react", "detach"]
    assert detached


def test_an_attach_hook_that_raises_attaches_nothing() -> None:
    class Refusing(Recorder):
        def on_attach(self) -> None:
            raise ValueError("not now")

    async def body() -> tuple[list[str], int]:
        async with Server(RecordingRobot()) as server, SensorHub(server) as hub:
            with pytest.raises(ValueError, match="not now"):
                hub.attach(Refusing("refusing"))
            await asyncio.sleep(0.2)
            return [c.name for c in server.clients], len(hub._subscribers)

    assert clock.run(body()) == ([], 0)


def test_a_detach_hook_that_raises_is_logged_and_detached_all_the_same(
    caplog: pytest.LogCaptureFixture,
) -> None:
    class Clumsy(Recorder):
        def on_detach(self) -> None:
            super().on_detach()
            raise ValueError("oops")

    async def body() -> list[str]:
        async with Server(RecordingRobot()) as server, SensorHub(server) as hub:
            hub.attach(Clumsy("clumsy")).detach()
            await asyncio.sleep(0.2)
            return [c.name for c in server.clients]

    assert clock.run(body()) == []
    assert "clumsy: on_detach raised" in caplog.text


def test_a_plain_reactor_needs_no_hooks_and_is_running() -> None:
    async def body() -> tuple[Plain, Status]:
        async with Server(RecordingRobot()) as server, SensorHub(server) as hub:
            plain = Plain()
            attached = hub.attach(plain)
            await asyncio.sleep(0.5)
            status = attached.status
            attached.detach()
            return plain, status

    plain, status = clock.run(body())
    assert plain.frames >= 5 and status is Status.RUNNING
    assert status_of(plain) is Status.RUNNING


def test_attached_again_a_client_starts_afresh_with_reset() -> None:
    async def body() -> list[CommandName]:
        robot = RecordingRobot()
        async with Server(robot) as server, SensorHub(server) as hub:
            navigator = Navigator()
            for _ in range(2):
                attached = hub.attach(navigator)
                await asyncio.sleep(0.5)
                attached.detach()
            return [c.name for c in robot.executed]

    names = clock.run(body())
    assert names.count(CommandName.RESET) == 2
    assert names[0] is CommandName.RESET and CommandName.GO_FRWD in names


def test_the_supervisor_tells_the_clients_it_drops_and_detaches_them_when_detached() -> None:
    async def body() -> tuple[Recorder, Recorder, list[str]]:
        async with Server(RecordingRobot()) as server, SensorHub(server) as hub:
            first, kept = Recorder("first"), Recorder("kept")
            registry: dict[str, Reactor] = {"first": first, "kept": kept, "halt": Halt()}
            phases = [
                Phase("one", {"first": 5, "kept": 6}, until=lambda f: f.time > 1),
                Phase("two", {"kept": 6, "halt": 2}),
            ]
            supervisor = Supervisor(hub, registry, phases)
            assert server.clients == ()  # nothing before it is attached
            attached = hub.attach(supervisor)
            await asyncio.sleep(2)
            assert [n for _, n in supervisor.history] == ["one", "two"]
            assert first.events == ["attach", "react", "detach"]
            attached.detach()
            await asyncio.sleep(0.2)
            still: tuple[Client, ...] = server.clients
            return first, kept, [c.name for c in still]

    first, kept, left = clock.run(body())
    assert first.events == ["attach", "react", "detach"]
    assert kept.events == ["attach", "react", "detach"]
    assert left == []


# -- the paper's clients: status and pure pieces ----------------------------------


def frame_at(pose: Pose, motion: Motion, time: float = 1.0) -> Frame:
    state = RobotState(time=time, pose=pose, linear=0.0, angular=0.0, motion=motion)
    return Frame(1, time, None, None, None, state)


def test_the_goal_seeker_succeeds_at_the_goal_and_starts_afresh_when_attached() -> None:
    seeker = GoalSeeker((2.0, 0.0))
    assert seeker.status is Status.RUNNING
    assert seeker.react(frame_at(Pose(0, 0, 0), Motion.FORWARD)) is None
    assert seeker.status is Status.RUNNING
    command = seeker.react(frame_at(Pose(1.95, 0.02, 0), Motion.FORWARD))
    assert command is not None and command.name is CommandName.STOP
    assert status_of(seeker) is Status.SUCCEEDED
    seeker.on_attach()
    assert seeker.status is Status.RUNNING


def test_the_door_finders_transitions_are_one_path_from_search_to_done() -> None:
    phase, path = DoorPhase.SEARCH, [DoorPhase.SEARCH]
    while phase in TRANSITIONS:
        phase = TRANSITIONS[phase][0]
        path.append(phase)
    assert path == list(DoorPhase)
    assert set(TRANSITIONS) == set(DoorPhase) - {DoorPhase.DONE}


def test_the_door_finder_steers_through_a_door_phase_by_phase() -> None:
    finder = DoorFinder()
    finder.phase, finder.target = DoorPhase.ALIGN, Door("left", 5.0, 0.9, 1.2, 0.0)
    seen: list[tuple[DoorPhase, CommandName | None]] = []

    def step(pose: Pose, motion: Motion) -> None:
        command = finder.react(frame_at(pose, motion))
        seen.append((finder.phase, None if command is None else command.name))

    step(Pose(5.5, 0, 0), Motion.FORWARD)  # past the door: back up
    step(Pose(5.0, 0, 0), Motion.BACKWARD)  # abeam: stop
    step(Pose(5.0, 0, 0), Motion.STOPPED)  # stopped: turn towards the door
    step(Pose(5.0, 0, 0.5), Motion.ROTATING)  # turning: wait
    step(Pose(5.0, 0, math.pi / 2), Motion.STOPPED)  # facing it: through
    step(Pose(5.0, 1.0, math.pi / 2), Motion.FORWARD)
    assert finder.status is Status.RUNNING
    step(Pose(5.0, 1.9, math.pi / 2), Motion.FORWARD)  # through_distance: done
    assert seen == [
        (DoorPhase.ALIGN, CommandName.GO_BKWD),
        (DoorPhase.STOP, CommandName.STOP),
        (DoorPhase.TURN, CommandName.TURN_LEFT),
        (DoorPhase.TURN, None),
        (DoorPhase.THROUGH, CommandName.GO_FRWD),
        (DoorPhase.THROUGH, CommandName.GO_FRWD),
        (DoorPhase.DONE, None),
    ]
    assert finder.status is Status.SUCCEEDED  # type: ignore[comparison-overlap]  # react changed it


def test_a_door_finder_detached_on_its_way_gives_the_door_up() -> None:
    finder = DoorFinder()
    finder.phase, finder.target = DoorPhase.TURN, Door("right", 5.0, 0.9, -1.2, 0.0)
    finder.on_detach()
    after: tuple[DoorPhase, Door | None, Status] = (finder.phase, finder.target, finder.status)
    assert after == (DoorPhase.SEARCH, None, Status.RUNNING)


def test_collision_avoidances_pieces_are_pure_functions() -> None:
    left, right = CommandName.TURN_LEFT, CommandName.TURN_RIGHT
    assert either_turn(2.0, 1.0, 0.1) is left and either_turn(1.0, 2.0, 0.1) is right
    assert either_turn(1.0, 1.05, 0.1) is None and either_turn(math.inf, math.inf, 0.1) is None
    cfg = AvoidanceConfig()
    assert shift_return("c", "f", 1.0, cfg) is None  # under way
    assert shift_return("c", "f", cfg.max_shift, cfg) == 1.0  # too long: undo it all
    assert shift_return("f", "f", 1.0, cfg) == cfg.return_fraction  # cleared
    assert shift_return("c", "c", 1.0, cfg) == 1.0  # a narrow passage begins
    assert centring_turn(0.8, 0.5, 0.12) is left and centring_turn(0.5, 0.8, 0.12) is right
    assert centring_turn(0.6, 0.55, 0.12) is None and centring_turn(math.inf, 0.5, 0.12) is None
    front_right = (True, False, False, False, False, False, True, False)  # bumpers 0 and 6
    assert contact_response(front_right) == (CommandName.GO_BKWD, left)
    rear_left = (False, False, True, False, False, False, False, False)  # bumper 2
    assert contact_response(rear_left) == (CommandName.GO_FRWD, right)
    assert contact_response((True, False, False, True, False, False, False, False))[0] is (
        CommandName.STOP
    )


def test_an_attached_reactor_takes_stream_settings() -> None:
    """``hub.attach`` passes a reactor's hold and limits on to its client: a
    teleop-like reactor with a hold masks a lower-priority one while it streams,
    and its over-fast command is clamped to its limit."""

    class Streaming:
        def __init__(self, name: str, priority: int, speed: float) -> None:
            self.name, self.priority, self.speed = name, priority, speed

        def react(self, frame: Frame) -> Command | None:
            return Command.velocity(self.speed, 0.0)

    async def body() -> tuple[list[tuple[str, float | None]], bool]:
        async with Server(RecordingRobot()) as server, SensorHub(server) as hub:
            hub.attach(Streaming("teleop", 1, 0.9), hold=1.0, max_speed=0.5, clamp=True)
            hub.attach(Streaming("navigator", 9, 0.2))
            await asyncio.sleep(2.0)
            holding = server.client("teleop").holding
            executed = [
                (d.winner.client, d.winner.command.linear)
                for d in server.history
                if d.winner is not None
            ]
            return executed, holding

    executed, holding = clock.run(body())
    assert holding
    assert executed, "nothing was executed"
    assert {name for name, _ in executed} == {"teleop"}
    assert all(linear == 0.5 for _, linear in executed)
