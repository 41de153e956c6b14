"""``python -m commanding_sensors.emulator --model p3dx --tcp HOST:PORT`` in its own
process, and a host that hangs: its event loop blocked, it sends nothing (no
PULSE), and the emulator's firmware watchdog stops the robot."""

from __future__ import annotations

import asyncio
import sys
import time

from commanding_sensors import Command
from commanding_sensors.pioneer import LinkState, PioneerRobot
from commanding_sensors.robot import Motion

WAIT = 10.0
COMMAND = [sys.executable, "-m", "commanding_sensors.emulator", "--model", "p3dx"]


async def test_the_firmware_watchdog_stops_the_robot_of_a_hung_host() -> None:
    emulator = await asyncio.create_subprocess_exec(
        *COMMAND,
        "--tcp",
        "127.0.0.1:0",
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
    )
    try:
        assert emulator.stdout is not None
        url = (await asyncio.wait_for(emulator.stdout.readline(), 60)).decode().strip()
        assert url.startswith("tcp://127.0.0.1:")
        async with PioneerRobot(url, connect_timeout=WAIT) as robot:
            assert robot.name == "commanding-sensors"
            await robot.execute(Command.go_forward(0.3))
            assert (await robot.read_state()).motion is Motion.FORWARD
            # The host hangs: its loop is blocked, nothing is sent, not even PULSE.
            time.sleep(3.5)  # noqa: ASYNC251 (the hang is the point)
            async with asyncio.timeout(WAIT):
                while True:
                    if robot.link is LinkState.UP and not (await robot.read_state()).linear:
                        break
                    await asyncio.sleep(0.1)
        emulator.terminate()
        _, err = await asyncio.wait_for(emulator.communicate(), 30)
        assert b"the watchdog stops the robot" in err
        assert b"over ARCOS" in err
    finally:
        if emulator.returncode is None:
            emulator.kill()
            await emulator.wait()
