"""Replay: a low-level controller that plays a trace's readings back.

:class:`ReplayRobot` implements :class:`~commanding_sensors.robot.Robot`.  Each state,
sonar and infrared read returns the next recorded reading of its kind at the
(virtual) time it was recorded, so the same clients, run in virtual time from the
same start, see exactly what they saw and make the same decisions.  The bumpers are
a state, traced only when they change: a bumper read returns the latest recorded
bumper state at or before the current loop time (stamped with that time), however
often it is read.  Commands are recorded in ``executed`` and change nothing: the
readings are the recorded ones.
"""

from __future__ import annotations

import asyncio
import bisect
from collections import deque
from typing import Any, TypeVar

from ..commands import Command
from ..robot import (
    BumperState,
    InfraredScan,
    RobotError,
    RobotLimits,
    RobotState,
    SonarScan,
)
from .trace import Trace

__all__ = ["ReplayRobot"]

R = TypeVar("R")

TIME_SLACK = 1e-6
"""s: a bumper change recorded at ``t`` is seen by a read at ``t`` less this (the
replay's sleeps may land a rounding error before the recorded times)"""


class ReplayRobot:
    """Plays back the readings of ``trace`` (see the module docstring)."""

    def __init__(self, trace: Trace) -> None:
        self.trace = trace
        self.limits = RobotLimits()
        self._queues: dict[str, deque[Any]] = {
            kind: deque(trace.of_kind(kind)) for kind in ("state", "sonar", "infrared")
        }
        self._bumpers: list[BumperState] = sorted(trace.of_kind("bumpers"), key=lambda b: b.time)
        self._bumper_times = [b.time for b in self._bumpers]
        self.executed: list[Command] = []
        self.stops = 0

    async def _next(self, kind: str) -> Any:
        queue = self._queues[kind]
        if not queue:
            raise RobotError(f"the trace has no more {kind} readings")
        reading = queue.popleft()
        await _until(reading.time)
        return reading

    @property
    def exhausted(self) -> bool:
        return not self._queues["sonar"]

    async def execute(self, command: Command) -> None:
        self.executed.append(command)

    async def stop(self) -> None:
        self.stops += 1

    async def read_state(self) -> RobotState:
        state: RobotState = await self._next("state")
        return state

    async def read_sonars(self) -> SonarScan:
        scan: SonarScan = await self._next("sonar")
        return scan

    async def read_infrared(self) -> InfraredScan:
        scan: InfraredScan = await self._next("infrared")
        return scan

    async def read_bumpers(self) -> BumperState:
        if not self._bumpers:
            raise RobotError("the trace has no bumper readings")
        await _until(self._bumper_times[0])  # nothing is known before the first
        now = asyncio.get_running_loop().time()
        index = bisect.bisect_right(self._bumper_times, now + TIME_SLACK) - 1
        return self._bumpers[max(index, 0)].model_copy(update={"time": now})


async def _until(when: float) -> None:
    delay = when - asyncio.get_running_loop().time()
    if delay > 0:
        await asyncio.sleep(delay)
