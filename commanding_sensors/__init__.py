"""commanding-sensors: sensors that command, a server that arbitrates by priority,
and one robot interface for a simulated or a real LABMATE-like base.

The public surface, in the paper's words:

- :class:`Command`, :class:`Verdict`, :class:`Outcome`: what clients ask, what they hear back;
- :class:`Server`, :class:`Client`, :class:`EmergencyExit`, :class:`Lock`: the multiplexer;
- :class:`SensorHub`: the one sensing task; :class:`DumbSensor`,
  :class:`IntelligentSensor`, :class:`CommandingSensor`, :class:`LogicalSensor`;
- the paper's clients: :class:`CollisionAvoidance` (Table 1 as a
  :class:`DecisionTable`), :class:`Navigator`, :class:`GoalSeeker`,
  :class:`DoorFinder`, and a :class:`Supervisor` that switches them;
- :class:`Robot`: the low-level controller's interface, implemented by
  :class:`SimulatedRobot` (in-process) and :class:`SerialRobot` (RS-232);
- :mod:`commanding_sensors.clock`: real time or fast virtual time.
"""

from . import clock
from .clients import (
    CollisionAvoidance,
    DecisionTable,
    DoorFinder,
    GoalSeeker,
    Navigator,
    Phase,
    Supervisor,
    goal_in_odometry,
)
from .commands import Command, CommandName, Outcome, Priority, Submission, Verdict
from .decision import Choice, decide
from .frames import Frame, Reactor
from .robot import (
    BumperState,
    CommandOutOfLimits,
    InfraredScan,
    Motion,
    Pose,
    Robot,
    RobotError,
    RobotLimits,
    RobotState,
    SonarScan,
    sonar_angles,
)
from .sensing import HubConfig, SensorHub
from .sensors import (
    CommandingSensor,
    ConfigError,
    DumbSensor,
    IntelligentSensor,
    LogicalSensor,
    ReactionConfig,
)
from .serial import LinkState, SerialRobot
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
    "CollisionAvoidance",
    "Command",
    "CommandName",
    "CommandOutOfLimits",
    "CommandingSensor",
    "ConfigError",
    "Control",
    "Decision",
    "DecisionTable",
    "DoorFinder",
    "DumbSensor",
    "EmergencyExit",
    "Frame",
    "GoalSeeker",
    "Hold",
    "HubConfig",
    "InfraredScan",
    "IntelligentSensor",
    "LinkState",
    "Lock",
    "LogicalSensor",
    "Motion",
    "Navigator",
    "Notice",
    "Outcome",
    "Phase",
    "Pose",
    "Priority",
    "ReactionConfig",
    "Reactor",
    "RecordingRobot",
    "Robot",
    "RobotError",
    "RobotLimits",
    "RobotState",
    "SensorHub",
    "SerialRobot",
    "Server",
    "ServerConfig",
    "ServerRecord",
    "ServerStopped",
    "SimConfig",
    "SimulatedRobot",
    "SonarScan",
    "Submission",
    "Subscription",
    "Supervisor",
    "Telemetry",
    "UnknownClient",
    "Verdict",
    "World",
    "WorldError",
    "clock",
    "decide",
    "goal_in_odometry",
    "sonar_angles",
]
