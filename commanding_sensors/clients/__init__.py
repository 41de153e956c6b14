"""The paper's clients, one module each: collision avoidance (a commanding sensor
driven by Table 1), the simple navigator, the goal seeker, the door finder, and a
supervisor that switches clients and priorities at run time."""

from .collision_avoidance import AvoidanceConfig, CollisionAvoidance, DecisionTable, Row
from .navigator import Navigator

__all__ = [
    "AvoidanceConfig",
    "CollisionAvoidance",
    "DecisionTable",
    "Navigator",
    "Row",
]
