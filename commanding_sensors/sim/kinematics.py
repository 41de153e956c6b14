"""A differential-drive base: limits, the true motion and the odometry.

The low-level controller turns a commanded ``(linear, angular)`` into wheel speeds
with the *nominal* geometry; the wheels then move the body with the *true*
geometry.  Odometry integrates the commanded (nominal) motion, so it drifts from
the truth by two systematic errors: the right/left wheel-diameter ratio and the
effective wheelbase (on the LABMATE, Borenstein measured 1.00121 and 337.2 mm
against 340 mm nominal: the defaults).  The mean wheel diameter is nominal.
:meth:`DriveConfig.from_description` takes them, and the limits, from a robot's
description.
"""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from ..description import RobotDescription
from ..robot import Pose

Positive = Annotated[float, Field(gt=0)]


class DriveConfig(BaseModel):
    """The base: speed and acceleration limits, turning rate, and the odometry
    errors (the defaults are the LABMATE's).  ``wheel_ratio = 1`` and
    ``wheelbase_true = wheelbase`` give perfect odometry."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    max_linear: Positive = 1.0
    """m/s"""
    max_angular: Positive = 1.5
    """rad/s"""
    max_linear_accel: Positive = 0.8
    """m/s², also the braking deceleration unless ``max_linear_decel`` says"""
    max_linear_decel: Positive | None = None
    """m/s², how fast the speed may fall (STOP's braking); ``None``: as it rises"""
    max_angular_accel: Positive = 3.0
    """rad/s²"""
    turn_rate: Positive = 0.8
    """rad/s, the rotation rate of TURN-LEFT / TURN-RIGHT"""
    wheelbase: Positive = 0.340
    """m, nominal: what the controller and the odometry believe"""
    wheelbase_true: Positive = 0.3372
    """m, effective"""
    wheel_ratio: Positive = 1.00121
    """right wheel diameter / left wheel diameter"""

    @classmethod
    def from_description(cls, description: RobotDescription) -> DriveConfig:
        """The drive of a described robot: its limits, wheel base and odometry errors."""
        lim, drive = description.limits, description.drive
        return cls(
            max_linear=lim.max_linear,
            max_angular=lim.max_angular,
            max_linear_accel=lim.linear_accel,
            max_linear_decel=lim.linear_decel,
            max_angular_accel=lim.angular_accel,
            turn_rate=lim.turn_rate,
            wheelbase=drive.wheel_base,
            wheelbase_true=drive.wheel_base_true or drive.wheel_base,
            wheel_ratio=drive.wheel_ratio,
        )

    def true_velocities(self, linear: float, angular: float) -> tuple[float, float]:
        """The body's true ``(linear, angular)`` when the controller commands these."""
        right = linear + angular * self.wheelbase / 2
        left = linear - angular * self.wheelbase / 2
        right *= 2 * self.wheel_ratio / (1 + self.wheel_ratio)
        left *= 2 / (1 + self.wheel_ratio)
        return (right + left) / 2, (right - left) / self.wheelbase_true


def arc(pose: Pose, linear: float, angular: float, dt: float) -> Pose:
    """Closed-form pose after ``dt`` seconds at constant ``(linear, angular)``."""
    x, y, th = pose
    if abs(angular) < 1e-12:
        return Pose(x + linear * dt * math.cos(th), y + linear * dt * math.sin(th), th)
    r = linear / angular
    th2 = th + angular * dt
    return Pose(x + r * (math.sin(th2) - math.sin(th)), y - r * (math.cos(th2) - math.cos(th)), th2)


def approach(current: float, target: float, max_step: float) -> float:
    """``current`` moved towards ``target`` by at most ``max_step``."""
    if target > current:
        return min(target, current + max_step)
    return max(target, current - max_step)


def wrap(angle: float) -> float:
    """An angle in radians wrapped to ``(-pi, pi]``."""
    wrapped = math.remainder(angle, math.tau)
    return math.pi if wrapped == -math.pi else wrapped
