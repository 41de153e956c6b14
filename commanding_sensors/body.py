"""The one transform from a robot's frame to the world's.

What a robot's body is (its footprint, where its sensors sit, its bumpers) is its
:class:`~commanding_sensors.description.RobotDescription`; the simulator, the
sensor models, the clients and the tooling read it from there.  ``BUMPER_COUNT``
stays for the LABMATE's serial protocol, which reports that many bumpers.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .robot import Pose

__all__ = ["BUMPER_COUNT", "to_world", "to_world_pose"]

BUMPER_COUNT = 8
"""The LABMATE's bumpers (its description's, counter-clockwise from the front
left), as its serial protocol reports them."""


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
