"""The Create 2 driver and emulator over a real pseudo-terminal, in front of the
real simulator (no mocks): the handshake, driving, turning on the encoders, every
packet answered with its size, the stream paused and resumed, a cliff dropping
Safe mode to Passive and stopping the robot, and the host deadman stopping a
robot whose server hangs.

Each test runs on its own ordinary (real-time) event loop, bounded so a broken
build fails instead of hanging; waits are for conditions, with generous bounds,
never for times.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable
from pathlib import Path

import pytest

from commanding_sensors import Command, Motion
from commanding_sensors.arbitration import ServerConfig
from commanding_sensors.create2 import oi
from commanding_sensors.create2.driver import STREAM_IDS, Create2Robot
from commanding_sensors.create2.emulator import serve_create2
from commanding_sensors.create2.oi import Hazards, Mode, Opcode
from commanding_sensors.description import load_description
from commanding_sensors.robot import LinkState, RobotError
from commanding_sensors.serial.link import PseudoTerminal, open_link
from commanding_sensors.server import Server
from commanding_sensors.sim import SimulatedRobot, World
from commanding_sensors.sim.sensors import cliffs_seen, wheels_dropped
from commanding_sensors.tooling.emulator import create2_hazards
from commanding_sensors.tooling.runner import parse_robot

WORLD = Path(__file__).resolve().parent.parent / "examples" / "worlds" / "hallway.toml"
TIMEOUT = 30.0


def real_time(test: Callable[[], Awaitable[None]]) -> None:
    asyncio.run(asyncio.wait_for(test(), TIMEOUT))


async def until(condition: Callable[[], bool], within: float = 10.0) -> None:
    """Wait for ``condition`` (a generous bound: this is real I/O on a busy machine)."""
    async with asyncio.timeout(within):
        while not condition():  # noqa: ASYNC110 (a condition on several objects, no event)
            await asyncio.sleep(0.01)


def simulator() -> SimulatedRobot:
    return SimulatedRobot(World.from_toml(WORLD), seed=1, realtime=True)


class Switches:
    """What the emulator's cliff sensors and wheel-drop switches report."""

    def __init__(self) -> None:
        self.now = Hazards()

    def __call__(self) -> Hazards:
        return self.now


def test_connect_enters_safe_mode_and_streams() -> None:
    async def main() -> None:
        async with serve_create2(simulator()) as served, Create2Robot(served.path) as robot:
            assert robot.link is LinkState.UP and robot.mode is Mode.SAFE
            assert served.emulator.mode is Mode.SAFE
            assert served.emulator.stream_ids == list(STREAM_IDS)
            state = await robot.read_state()
            assert state.motion is Motion.STOPPED
            assert len((await robot.read_infrared()).ranges) == 6
            assert (await robot.read_bumpers()).pressed == (False, False)
            assert (await robot.read_sonars()).ranges == ()
            closed = robot
        await until(lambda: served.emulator.mode is Mode.PASSIVE)  # left in Passive: motors off
        assert closed.link is LinkState.CLOSED

    real_time(main)


def test_driving_and_a_turn_closed_on_the_encoders() -> None:
    async def main() -> None:
        sim = simulator()
        async with serve_create2(sim) as served, Create2Robot(served.path, deadman=5) as robot:
            await robot.execute(Command.go_forward(0.3))
            await until(lambda: robot.odometry.pose.x > 0.3)
            await robot.execute(Command.stop())
            await until(lambda: sim.motion is Motion.STOPPED)
            await asyncio.sleep(0.1)
            # the encoder odometry follows the simulator's own
            assert robot.odometry.pose.x == pytest.approx(sim.odometry.x, abs=0.01)
            await robot.execute(Command.turn_left(90))
            assert (await robot.read_state()).motion is Motion.ROTATING
            await until(lambda: robot._turn is None)
            await until(lambda: sim.motion is Motion.STOPPED)
            await asyncio.sleep(0.1)
            turned = math.degrees(robot.odometry.pose.heading)
            # within 4 degrees on a quiet machine; on a loaded one the frame that
            # ends the turn and the stop it sends are late by up to ~0.1 s (94.4)
            assert turned == pytest.approx(90, abs=8)
            assert math.degrees(sim.odometry.heading) == pytest.approx(turned, abs=2)

    real_time(main)


class Host:
    """A bare host on the pty: writes commands, collects what comes back."""

    def __init__(self) -> None:
        self.received = bytearray()
        self.link: object = None

    async def open(self, path: str) -> None:
        self.link = await open_link(path, self.received.extend, lambda exc: None, baudrate=115200)

    def send(self, data: bytes) -> None:
        self.link.write(data)  # type: ignore[attr-defined]

    async def take(self, n: int) -> bytes:
        await until(lambda: len(self.received) >= n)
        out = bytes(self.received[:n])
        del self.received[:n]
        return out


def test_sensors_and_query_list_answer_every_packet_with_its_size() -> None:
    async def main() -> None:
        async with serve_create2(simulator()) as served:
            host = Host()
            await host.open(served.path)
            # song, LEDs, digit LEDs, a schedule and an unknown opcode first: still in step
            host.send(bytes([Opcode.START, Opcode.SAFE, 140, 0, 2, 60, 16, 64, 16]))
            host.send(bytes([139, 2, 0, 128, 164, 72, 73, 33, 32, 0xFF, 167, *range(15)]))
            ids = sorted([*oi.PACKET_SIZES, *oi.GROUPS])
            for packet in ids:
                host.send(bytes([Opcode.SENSORS, packet]))
                reply = await host.take(oi.packet_size(packet))
                assert len(reply) == oi.packet_size(packet)
                if packet == 35:
                    assert reply == bytes([Mode.SAFE])
            host.send(bytes([Opcode.QUERY_LIST, 3, 100, 35, 43]))
            reply = await host.take(80 + 1 + 2)
            assert reply[80] == Mode.SAFE
            await asyncio.sleep(0.1)
            assert not host.received  # nothing more than asked for
            assert served.emulator.decoder.stats.unknown == 1
            assert served.emulator.stats.skipped == 4

    real_time(main)


def test_stream_pause_and_resume() -> None:
    async def main() -> None:
        async with serve_create2(simulator()) as served:
            host = Host()
            await host.open(served.path)
            host.send(bytes([Opcode.START]) + oi.stream_request([7, 35, 106]))
            decoder = oi.StreamDecoder([7, 35, 106])
            frames: list[oi.StreamFrame] = []

            async def collect(n: int) -> None:
                async def more() -> None:
                    while len(frames) < n:
                        frames.extend(decoder.feed(bytes(host.received)))
                        host.received.clear()
                        await asyncio.sleep(0.01)

                await asyncio.wait_for(more(), 10)

            await collect(5)
            assert frames[-1].values[35] == Mode.PASSIVE and 51 in frames[-1].values
            host.send(bytes([Opcode.PAUSE_RESUME_STREAM, 0]))
            await until(lambda: not served.emulator.streaming)
            await asyncio.sleep(0.05)
            host.received.clear()
            await asyncio.sleep(0.2)
            assert not host.received
            host.send(bytes([Opcode.PAUSE_RESUME_STREAM, 1]))
            count = len(frames)
            await collect(count + 3)
            assert decoder.stats.checksum_errors == 0

    real_time(main)


def test_drive_radius_on_the_emulator() -> None:
    async def main() -> None:
        sim = simulator()
        async with serve_create2(sim) as served:
            host = Host()
            await host.open(served.path)
            host.send(bytes([Opcode.START]))
            host.send(oi.drive(200, oi.SPIN_CCW))  # Passive: ignored
            await until(lambda: served.emulator.stats.ignored == 1)
            host.send(bytes([Opcode.SAFE]) + oi.drive(200, oi.SPIN_CCW))
            await until(lambda: sim.motion is Motion.ROTATING)
            v = served.emulator.values
            assert (v[41], v[42]) == (200, -200)
            host.send(oi.drive(200, -500))  # an arc to the right
            await until(lambda: v[41] != 200)
            assert v[42] > v[41] > 0
            host.send(oi.drive(-100, 32767))
            await until(lambda: sim.motion is Motion.BACKWARD)
            host.send(bytes([Opcode.STOP]))
            await until(lambda: served.emulator.mode is Mode.OFF)
            await until(lambda: sim.motion is Motion.STOPPED)

    real_time(main)


def test_a_cliff_stops_the_robot_in_safe_mode() -> None:
    async def main() -> None:
        sim = simulator()
        hazards = Switches()
        emergencies: list[str] = []
        async with (
            serve_create2(sim, hazards=hazards) as served,
            Create2Robot(served.path, on_emergency=emergencies.append) as robot,
        ):
            await robot.execute(Command.go_forward(0.3))
            await until(lambda: sim.motion is Motion.FORWARD)
            hazards.now = Hazards(cliffs=(False, True, False, False))
            await until(lambda: robot.emergency is not None)
            assert served.emulator.mode is Mode.PASSIVE
            await until(lambda: sim.motion is Motion.STOPPED)
            assert emergencies and "cliff front left" in emergencies[0]
            with pytest.raises(RobotError, match="RESET"):
                await robot.execute(Command.go_forward(0.3))
            # the cliff gone, a RESET enters Safe mode again and motion is allowed
            hazards.now = Hazards()
            await robot.execute(Command.reset())
            await until(lambda: robot.mode is Mode.SAFE)
            await robot.execute(Command.go_backward(0.1))
            await until(lambda: sim.motion is Motion.BACKWARD)

    real_time(main)


def test_full_mode_ignores_the_cliff() -> None:
    async def main() -> None:
        sim = simulator()
        hazards = Switches()
        async with (
            serve_create2(sim, hazards=hazards) as served,
            Create2Robot(served.path, full=True) as robot,
        ):
            assert served.emulator.mode is Mode.FULL
            await robot.execute(Command.go_forward(0.2))
            hazards.now = Hazards(wheel_drops=(True, False))
            await until(lambda: robot.hazards.wheel_drops == (True, False))
            assert robot.emergency is None and sim.motion is Motion.FORWARD

    real_time(main)


def test_the_host_deadman_stops_a_robot_whose_server_hangs() -> None:
    async def main() -> None:
        sim = simulator()
        async with serve_create2(sim) as served, Create2Robot(served.path) as robot:
            config = ServerConfig(deadman=None)  # the server's own deadman off
            async with Server(robot, config=config) as server:
                client = server.connect("hangs", priority=5)
                await client.submit(Command.go_forward(0.2))
                await until(lambda: sim.motion is Motion.FORWARD)
                # the client and the server go quiet: nothing more is executed
                await until(lambda: robot.deadman_stops == 1)
                await until(lambda: sim.motion is Motion.STOPPED)
                assert served.emulator.values[41] == served.emulator.values[42] == 0

    real_time(main)


def test_a_lost_stream_stops_the_robot_and_the_link_comes_back() -> None:
    async def main() -> None:
        sim = simulator()
        cable = PseudoTerminal()
        try:
            async with serve_create2(sim, cable) as served:
                robot = Create2Robot(cable.path, deadman=None)
                await robot.__aenter__()
                await robot.execute(Command.go_forward(0.2))
                await until(lambda: sim.motion is Motion.FORWARD)
                served.emulator.streaming = False  # the robot goes silent
                await until(lambda: robot.link_losses == 1)
                await until(lambda: sim.motion is Motion.STOPPED)  # the blind stop got through
                await until(lambda: robot.link is LinkState.UP)  # Stream asked for again
            # the robot's end of the cable gone for good: motion refused
            await until(lambda: robot.link is LinkState.DOWN)
            with pytest.raises(RobotError, match="link down"):
                await robot.execute(Command.go_forward(0.2))
            assert (await robot.read_state()).motion is Motion.STOPPED
            async with serve_create2(sim, cable):  # back on the same cable
                await until(lambda: robot.link is LinkState.UP)
                await robot.execute(Command.go_forward(0.1))
                await until(lambda: sim.motion is Motion.FORWARD)
                await robot.aclose()
        finally:
            cable.close()

    real_time(main)


STAIRS = {
    "name": "landing",
    "start": {"x": 1.0, "y": 1.0},
    "rooms": [{"min": [0.0, 0.0], "max": [6.0, 2.0]}],
    "cliffs": [{"min": [3.0, 0.0], "max": [4.0, 2.0], "label": "stairs down"}],
}


def test_cliff_areas_and_the_simulated_cliff_sensors() -> None:
    world = World.from_dict(STAIRS)
    assert world.over_cliff([(3.5, 1.0), (2.9, 1.0), (4.0, 2.0)]).tolist() == [True, False, True]
    create2 = load_description("create2")
    # facing the stairs, the front of the body over the edge by 1.5 cm: the front
    # cliff sensors (just inside the bumper) look down past it; the side ones not yet
    at_edge = (3.0 - 0.16 + 0.005, 1.0, 0.0)
    assert cliffs_seen(world, create2, at_edge) == (False, True, True, False)
    assert cliffs_seen(world, create2, (1.0, 1.0, 0.0)) == (False,) * 4
    assert wheels_dropped(world, create2, (3.2, 1.0, math.pi / 2)) == (True, True)
    with pytest.raises(ValueError, match="min"):
        World.from_dict({**STAIRS, "cliffs": [{"min": [4.0, 0.0], "max": [3.0, 2.0]}]})


def test_the_simulated_create2_stops_at_the_stairs_in_safe_mode() -> None:
    async def main() -> None:
        world = World.from_dict(STAIRS)
        sim = SimulatedRobot(world, realtime=True, description=load_description("create2"))
        async with (
            serve_create2(sim, hazards=create2_hazards(sim)) as served,
            Create2Robot(served.path, deadman=None) as robot,
        ):
            await robot.execute(Command.go_forward(0.3))
            await until(lambda: robot.emergency is not None, within=20)
            await until(lambda: sim.motion is Motion.STOPPED)
            assert served.emulator.mode is Mode.PASSIVE
            assert "cliff front" in str(robot.emergency)
            assert sim.true_pose.x < 3.0  # the wheels still on the landing
            assert not any(wheels_dropped(world, sim.description, sim.true_pose))

    real_time(main)


def test_the_runners_take_a_create2_port() -> None:
    assert parse_robot("create2:/dev/ttyUSB0") == ("create2", "/dev/ttyUSB0", 115200)
    assert parse_robot("create2:/dev/ttyUSB0@19200") == ("create2", "/dev/ttyUSB0", 19200)
    assert parse_robot("serial:/dev/ttyS0") == ("serial", "/dev/ttyS0", 9600)
    with pytest.raises(ValueError, match="create2:PORT"):
        parse_robot("create2:")
    with pytest.raises(ValueError, match="baud rate"):
        parse_robot("create2:/dev/ttyUSB0@fast")
