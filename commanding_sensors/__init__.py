"""commanding-sensors: sensors that command, a server that arbitrates by priority,
and one robot interface for a simulated or a real LABMATE-like base."""

from .commands import Command, CommandName, Executed, Outcome, Priority, Verdict
from .robot import (
    BumperState,
    InfraredScan,
    Motion,
    Pose,
    Robot,
    RobotError,
    RobotState,
    SonarScan,
    sonar_angles,
)
from .testing import RecordingRobot

__all__ = [
    "BumperState",
    "Command",
    "CommandName",
    "Executed",
    "InfraredScan",
    "Motion",
    "Outcome",
    "Pose",
    "Priority",
    "RecordingRobot",
    "Robot",
    "RobotError",
    "RobotState",
    "SonarScan",
    "Verdict",
    "sonar_angles",
]
