"""The goal seeker: a general controller that keeps turning the robot towards a
goal location, from odometry.

:Reads: the robot's state in each frame (odometry pose, motion).
:Commands: at priority **5** (between collision avoidance, 1, and the navigator,
    9): TURN-LEFT / TURN-RIGHT towards the goal when the bearing error exceeds
    ``turn_above``, at most once every ``period`` seconds (so that collision
    avoidance, which outranks it, gets the robot clear of a wall before it turns
    back); STOP on every frame once within ``tolerance`` of the goal.
:Status: succeeded once within ``tolerance`` of the goal (attached again: running).

The goal is in the odometry frame, which starts at the robot's pose at its last
RESET; :func:`goal_in_odometry` converts a world goal for a robot starting at a
known world pose.  The decision is the pure function :func:`steer`.
"""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from ..commands import Command, CommandName
from ..description import RobotDescription
from ..frames import Behaviour, Frame, Status
from ..robot import Motion, Pose

__all__ = ["PRIORITY", "GoalSeeker", "SeekerConfig", "goal_in_odometry", "steer"]

PRIORITY = 5
NAME = "Goal Seeker"


class SeekerConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    tolerance: Annotated[float, Field(gt=0)] = 0.12
    """m: closer than this to the goal is there (it stops the robot)"""
    turn_above: Annotated[float, Field(gt=0, le=180)] = 20.0
    """degrees of bearing error it always turns for"""
    miss: Annotated[float, Field(gt=0)] = 0.06
    """m: it also turns when the robot, held on its heading, would pass the goal
    wider than this (bearing errors under 2 degrees are let be)"""
    max_turn: Annotated[float, Field(gt=0, le=180)] = 45.0
    """degrees: the largest turn it asks for at once"""
    period: Annotated[float, Field(ge=0)] = 3.0
    """s between two of its turns"""

    @classmethod
    def for_description(cls, description: RobotDescription) -> SeekerConfig:
        """The defaults (the LABMATE's), with the time it leaves collision
        avoidance to get the robot clear of a wall grown for a robot that gets
        back to speed more slowly after a turn: ``period`` times the ratio of the
        LABMATE's acceleration (0.8 m/s²) to the robot's."""
        accel = description.limits.linear_accel
        return cls(period=cls().period * (_LABMATE_ACCEL / accel))


_LABMATE_ACCEL = 0.8
"""m/s²: the LABMATE's linear acceleration, for which the defaults were chosen"""


def goal_in_odometry(start: Pose, goal: tuple[float, float]) -> tuple[float, float]:
    """A world goal in the odometry frame of a robot whose odometry is zero at the
    world pose ``start``."""
    dx, dy = goal[0] - start.x, goal[1] - start.y
    c, s = math.cos(start.heading), math.sin(start.heading)
    return c * dx + s * dy, -s * dx + c * dy


def steer(
    pose: Pose, goal: tuple[float, float], config: SeekerConfig
) -> tuple[CommandName, float] | None:
    """``(STOP, 0)`` at the goal, ``(TURN_LEFT | TURN_RIGHT, degrees)`` when off
    course (a :class:`CommandName` and an angle), ``None`` when on course."""
    dx, dy = goal[0] - pose.x, goal[1] - pose.y
    if math.hypot(dx, dy) < config.tolerance:
        return CommandName.STOP, 0.0
    distance = math.hypot(dx, dy)
    error = math.degrees(math.remainder(math.atan2(dy, dx) - pose.heading, math.tau))
    # Tolerated: what keeps the pass within `miss` of the goal, at most turn_above.
    tolerated = min(config.turn_above, math.degrees(math.asin(min(1.0, config.miss / distance))))
    if abs(error) <= max(tolerated, 2.0):
        return None
    angle = min(abs(error), config.max_turn)
    return (CommandName.TURN_LEFT if error > 0 else CommandName.TURN_RIGHT), angle


class GoalSeeker(Behaviour):
    """``react(frame)``: towards ``goal`` (odometry frame)."""

    def __init__(
        self,
        goal: tuple[float, float],
        config: SeekerConfig | None = None,
        name: str = NAME,
        priority: int = PRIORITY,
    ) -> None:
        self.goal = goal
        self.config = config or SeekerConfig()
        self.name = name
        self.priority = priority
        self.on_attach()

    def on_attach(self) -> None:
        """Called when attached (and once when made): running, no turn made yet."""
        self.status = Status.RUNNING
        self._turned_at = -math.inf

    def react(self, frame: Frame) -> Command | None:
        state = frame.state
        if state is None or state.motion is Motion.ROTATING:
            return None
        action = steer(state.pose, self.goal, self.config)
        if action is None:
            return None
        name, angle = action
        if name is CommandName.STOP:
            self.status = Status.SUCCEEDED
            return Command.stop()
        if state.motion is Motion.STOPPED or frame.time - self._turned_at < self.config.period:
            return None
        self._turned_at = frame.time
        if name is CommandName.TURN_LEFT:
            return Command.turn_left(angle)
        return Command.turn_right(angle)
