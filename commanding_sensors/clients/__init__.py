"""The paper's clients, one module each: collision avoidance (a commanding sensor
driven by Table 1), the simple navigator, the goal seeker, the door finder, and a
supervisor that switches clients and priorities at run time.

Each is a *reactor* (``name``, ``priority``, ``react(frame) -> Command | None``)
with a lifecycle (:class:`~commanding_sensors.frames.Behaviour`: ``on_attach``,
``on_detach``, a ``status``); :meth:`commanding_sensors.sensing.SensorHub.attach`
runs one as a server client.
"""

from .collision_avoidance import (
    AvoidanceConfig,
    CollisionAvoidance,
    DecisionTable,
    Row,
    centring_turn,
    contact_response,
    either_turn,
    shift_return,
)
from .door_finder import TRANSITIONS, Door, DoorFinder, DoorFinderConfig, DoorPhase, GapDetector
from .goal_seeker import GoalSeeker, SeekerConfig, goal_in_odometry, steer
from .navigator import Navigator
from .supervisor import Halt, Phase, Supervisor

__all__ = [
    "TRANSITIONS",
    "AvoidanceConfig",
    "CollisionAvoidance",
    "DecisionTable",
    "Door",
    "DoorFinder",
    "DoorFinderConfig",
    "DoorPhase",
    "GapDetector",
    "GoalSeeker",
    "Halt",
    "Navigator",
    "Phase",
    "Row",
    "SeekerConfig",
    "Supervisor",
    "centring_turn",
    "contact_response",
    "either_turn",
    "goal_in_odometry",
    "shift_return",
    "steer",
]
