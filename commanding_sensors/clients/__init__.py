"""The paper's clients, one module each: collision avoidance (a commanding sensor
driven by Table 1), the simple navigator, the goal seeker, the door finder, and a
supervisor that switches clients and priorities at run time.

Each is a *reactor* (``name``, ``priority``, ``react(frame) -> Command | None``);
:meth:`commanding_sensors.sensing.SensorHub.attach` runs one as a server client.
"""

from .collision_avoidance import AvoidanceConfig, CollisionAvoidance, DecisionTable, Row
from .door_finder import Door, DoorFinder, DoorFinderConfig, GapDetector
from .goal_seeker import GoalSeeker, SeekerConfig, goal_in_odometry, steer
from .navigator import Navigator
from .supervisor import Halt, Phase, Supervisor

__all__ = [
    "AvoidanceConfig",
    "CollisionAvoidance",
    "DecisionTable",
    "Door",
    "DoorFinder",
    "DoorFinderConfig",
    "GapDetector",
    "GoalSeeker",
    "Halt",
    "Navigator",
    "Phase",
    "Row",
    "SeekerConfig",
    "Supervisor",
    "goal_in_odometry",
    "steer",
]
