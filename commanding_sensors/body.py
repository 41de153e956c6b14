"""The robot's body, defined once: its size, where its sonars sit, how many bumpers
it has, and the one transform from its frame to the world's.

The simulator, the sensor models and the experiment tooling all read these; they
are the LABMATE's, as the simulator models it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .robot import Pose

__all__ = ["BODY_LENGTH", "BODY_WIDTH", "BUMPER_COUNT", "RING_RADIUS", "to_world", "to_world_pose"]

BODY_LENGTH = 0.70
"""m, front to back (the drive's ``length``)."""
BODY_WIDTH = 0.60
"""m, side to side (the drive's ``width``)."""
RING_RADIUS = 0.25
"""m from the body's centre to the sonar ring (a sonar's range is from there)."""
BUMPER_COUNT = 8
"""Bumpers around the body, counter-clockwise from the front left."""


def to_world(origin: Pose | tuple[float, float, float], local: ArrayLike) -> NDArray[np.float64]:
    """Points ``(..., 2)`` or poses ``(..., 3)`` given in the frame of ``origin`` (a
    robot's body at that pose, or odometry that starts at it), in the world frame:
    rotated by the origin's heading, moved to its position, and a pose's heading
    turned by it.  The one pose transform of the library."""
    x0, y0, h0 = origin
    c, s = math.cos(h0), math.sin(h0)
    points = np.asarray(local, dtype=np.float64)
    out = points.copy()
    u, v = points[..., 0], points[..., 1]
    out[..., 0] = x0 + c * u - s * v
    out[..., 1] = y0 + s * u + c * v
    if points.shape[-1] > 2:
        out[..., 2] = h0 + points[..., 2]
    return out


def to_world_pose(origin: Pose, local: Pose) -> Pose:
    """One pose in the frame of ``origin``, in the world frame (:func:`to_world`)."""
    x, y, heading = to_world(origin, local).tolist()
    return Pose(x, y, heading)
