"""commanding-sensors: sensors that command, a server that arbitrates by priority,
and one robot interface for a simulated or a real LABMATE-like base.

The public surface, in the paper's words:

- :class:`Command`, :class:`Verdict`, :class:`Outcome`: what clients ask, what they hear back;
- :class:`Server`, :class:`Client`, :class:`EmergencyExit`, :class:`Lock`: the multiplexer;
- :class:`Robot`: the low-level controller's interface, implemented by
  :class:`SimulatedRobot` (in-process) and the serial driver;
- :mod:`commanding_sensors.clock`: real time or fast virtual time.
"""

from . import clock
from .commands import Command, CommandName, Outcome, Priority, Submission, Verdict
from .decision import Choice, decide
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
from .server import (
    Client,
    ClientDisconnected,
    Control,
    Decision,
    EmergencyExit,
    Hold,
    Lock,
    Notice,
    Server,
    ServerConfig,
    ServerRecord,
    ServerStopped,
    Subscription,
    UnknownClient,
)
from .sim import SimConfig, SimulatedRobot, Telemetry, World, WorldError
from .testing import RecordingRobot

__all__ = [
    "BumperState",
    "Choice",
    "Client",
    "ClientDisconnected",
    "Command",
    "CommandName",
    "Control",
    "Decision",
    "EmergencyExit",
    "Hold",
    "InfraredScan",
    "Lock",
    "Motion",
    "Notice",
    "Outcome",
    "Pose",
    "Priority",
    "RecordingRobot",
    "Robot",
    "RobotError",
    "RobotState",
    "Server",
    "ServerConfig",
    "ServerRecord",
    "ServerStopped",
    "SimConfig",
    "SimulatedRobot",
    "SonarScan",
    "Submission",
    "Subscription",
    "Telemetry",
    "UnknownClient",
    "Verdict",
    "World",
    "WorldError",
    "clock",
    "decide",
    "sonar_angles",
]
