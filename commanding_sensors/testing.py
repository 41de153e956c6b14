"""A small robot that only records what it is told: for tests, benchmarks and for
trying the server without a simulator; and :func:`building`, the grid of rooms
the simulator's tests and benchmark measure in.

It moves nowhere and senses nothing (every range is ``inf``), but it keeps the
motion state a real base would report, records every command it executed and every
stop, and can be made slow (``delay``) or faulty (``fail_on``) to exercise the
server's rules.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable

from .commands import Command, CommandName
from .robot import (
    INFRARED_COUNT,
    SONAR_COUNT,
    BumperState,
    InfraredScan,
    Motion,
    Pose,
    RobotError,
    RobotLimits,
    RobotState,
    SonarScan,
)
from .sim.world import World

_MOTION_OF = {
    CommandName.GO_FRWD: Motion.FORWARD,
    CommandName.GO_BKWD: Motion.BACKWARD,
    CommandName.TURN_LEFT: Motion.ROTATING,
    CommandName.TURN_RIGHT: Motion.ROTATING,
    CommandName.STOP: Motion.STOPPED,
}


class RecordingRobot:
    """Implements :class:`~commanding_sensors.robot.Robot`; records, never moves.

    ``delay``: seconds each ``execute`` takes; ``turns``: event-loop turns it yields
    besides (both 0: it returns at once, without yielding).  ``fail_on``: a
    predicate; ``execute`` raises :class:`RobotError` for the commands it accepts.
    ``on_execute`` is called with each command as its ``execute`` begins.  ``executed``
    lists executed commands in order (unless ``keep`` is false); ``stops`` counts
    stops and ``stops_while_executing`` those that came during an ``execute``.
    Setting ``stop_fails`` makes ``stop`` raise :class:`RobotError` (a dead link).
    A robot that misbehaves worse: ``raises`` is what a failing ``execute`` raises
    (default :class:`RobotError`; ``asyncio.CancelledError`` for a driver that leaks
    one); ``stop_delay`` and ``read_delay`` make ``stop`` and ``read_state`` take that
    long (``math.inf``: they hang); ``on_stop`` is called as each ``stop`` begins.
    ``limits`` are the robot's :class:`~commanding_sensors.robot.RobotLimits`.
    """

    def __init__(
        self,
        *,
        delay: float = 0.0,
        turns: int = 0,
        fail_on: Callable[[Command], bool] | None = None,
        on_execute: Callable[[Command], None] | None = None,
        keep: bool = True,
        limits: RobotLimits | None = None,
        raises: Callable[[str], BaseException] = RobotError,
    ) -> None:
        self.limits = limits if limits is not None else RobotLimits()
        self.raises = raises
        self.stop_delay = 0.0
        self.read_delay = 0.0
        self.on_stop: Callable[[], None] | None = None
        self.delay = delay
        self.turns = turns
        self.fail_on = fail_on
        self.on_execute = on_execute
        self.keep = keep
        self.stops_while_executing = 0
        self.stop_fails = False
        self.executed: list[Command] = []
        self.executed_count = 0
        self.stops = 0
        self.motion = Motion.STOPPED
        self.linear = 0.0
        self.angular = 0.0
        self.executing = False

    async def execute(self, command: Command) -> None:
        self.executing = True
        if self.on_execute is not None:
            self.on_execute(command)
        try:
            if self.delay > 0:
                await asyncio.sleep(self.delay)
            for _ in range(self.turns):
                await asyncio.sleep(0)
            if self.fail_on is not None and self.fail_on(command):
                raise self.raises(f"refused {command}")
            self.executed_count += 1
            if self.keep:
                self.executed.append(command)
            self._apply(command)
        finally:
            self.executing = False

    def _apply(self, command: Command) -> None:
        if command.name is CommandName.VELOCITY:
            assert command.linear is not None and command.angular is not None
            self.linear, self.angular = command.linear, command.angular
            if command.linear > 0:
                self.motion = Motion.FORWARD
            elif command.linear < 0:
                self.motion = Motion.BACKWARD
            else:
                self.motion = Motion.ROTATING if command.angular else Motion.STOPPED
            return
        if command.name in _MOTION_OF:
            self.motion = _MOTION_OF[command.name]
            self.linear = {Motion.FORWARD: 1.0, Motion.BACKWARD: -1.0}.get(self.motion, 0.0) * (
                command.speed or 0.0
            )

    async def stop(self) -> None:
        if self.on_stop is not None:
            self.on_stop()
        await _take(self.stop_delay)
        if self.stop_fails:
            raise RobotError("stop failed")
        self.stops += 1
        if self.executing:
            self.stops_while_executing += 1
        self.motion = Motion.STOPPED
        self.linear = self.angular = 0.0

    @property
    def moving(self) -> bool:
        return self.motion is not Motion.STOPPED

    def _now(self) -> float:
        return asyncio.get_running_loop().time()

    async def read_state(self) -> RobotState:
        await _take(self.read_delay)
        return RobotState(
            time=self._now(),
            pose=Pose(0.0, 0.0, 0.0),
            linear=self.linear,
            angular=self.angular,
            motion=self.motion,
        )

    async def read_sonars(self) -> SonarScan:
        now = self._now()
        return SonarScan(
            time=now,
            ranges=(math.inf,) * SONAR_COUNT,
            times=(now,) * SONAR_COUNT,
            pose=Pose(0.0, 0.0, 0.0),
        )

    async def read_infrared(self) -> InfraredScan:
        return InfraredScan(time=self._now(), ranges=(math.inf,) * INFRARED_COUNT)

    async def read_bumpers(self) -> BumperState:
        return BumperState(time=self._now(), pressed=(False,) * 8)


async def _take(seconds: float) -> None:
    """Take ``seconds`` (``inf``: for ever, until cancelled)."""
    if seconds == math.inf:
        await asyncio.get_running_loop().create_future()
    elif seconds > 0:
        await asyncio.sleep(seconds)


ROOM = 5.0
"""m: the side of one room of :func:`building`"""


def building(nx: int, ny: int, *, start_in_middle: bool = False) -> World:
    """A grid of ``nx x ny`` rooms of ``ROOM`` x ``ROOM`` (4 walls each), each with
    a 1 x 0.6 m box tilted 20 degrees: 8 segments a room, so ``building(3, 2)`` has
    48 and ``building(9, 7)`` 504.  The robot starts 1.6 m and 2 m into the first
    room, or into the middle one."""
    rooms = [
        {"min": [ROOM * i, ROOM * j], "max": [ROOM * (i + 1), ROOM * (j + 1)]}
        for i in range(nx)
        for j in range(ny)
    ]
    boxes = [
        {"center": [ROOM * i + 3.8, ROOM * j + 3.6], "size": [1.0, 0.6], "angle_deg": 20.0}
        for i in range(nx)
        for j in range(ny)
    ]
    i, j = (nx // 2, ny // 2) if start_in_middle else (0, 0)
    start = {"x": ROOM * i + 1.6, "y": ROOM * j + 2.0, "heading_deg": 0.0}
    data = {"name": f"building {nx}x{ny}", "start": start, "rooms": rooms, "boxes": boxes}
    return World.from_dict(data)
