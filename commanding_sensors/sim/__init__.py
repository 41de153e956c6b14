"""The simulated LABMATE: a world from a TOML file, a differential-drive base with
drifting odometry, a sonar ring, infrared sensors and bumpers, behind the same
:class:`~commanding_sensors.robot.Robot` interface as the serial driver."""

from .kinematics import DriveConfig
from .robot import SimConfig, SimulatedRobot
from .sensors import BumperConfig, InfraredConfig, SonarConfig
from .telemetry import (
    CollisionRecord,
    CommandRecord,
    PlacedRecord,
    PoseRecord,
    Record,
    Telemetry,
)
from .world import Door, World, WorldError

__all__ = [
    "BumperConfig",
    "CollisionRecord",
    "CommandRecord",
    "Door",
    "DriveConfig",
    "InfraredConfig",
    "PlacedRecord",
    "PoseRecord",
    "Record",
    "SimConfig",
    "SimulatedRobot",
    "SonarConfig",
    "Telemetry",
    "World",
    "WorldError",
]
