"""commanding-sensors: sensors that command, a server that arbitrates by priority,
and one robot interface for a simulated or a real LABMATE-like base.

``__all__`` is the public API, by one rule: **what a program uses to build
controllers and run them on a robot** — what it constructs or implements, what
it is given back, what it catches — re-exported from the layer below the tooling
that defines it.  Nothing else is here: the experiment tooling
(:mod:`commanding_sensors.tooling`: runner, traces, replay, figures), the test
doubles (:mod:`commanding_sensors.testing`), the parts' finer configuration and
the internals of a layer (the arbitration core, the decision function, codecs and
kernels) are imported from their modules.  Importing the package imports neither
the tooling nor matplotlib.  In the paper's words:

- :class:`Command`, :class:`Verdict`, :class:`Outcome`: what clients ask, what they hear back;
- :class:`Server`, :class:`Client`, :class:`EmergencyExit`, :class:`Lock`: the multiplexer;
- :class:`SensorHub`: the one sensing task; :class:`DumbSensor`,
  :class:`IntelligentSensor`, :class:`CommandingSensor`, :class:`LogicalSensor`;
- the paper's clients: :class:`CollisionAvoidance` (Table 1 as a
  :class:`DecisionTable`), :class:`Navigator`, :class:`GoalSeeker`,
  :class:`DoorFinder`, and a :class:`Supervisor` that switches them;
- :class:`Robot`: the low-level controller's interface, implemented by
  :class:`SimulatedRobot` (in-process) and :class:`SerialRobot` (RS-232);
  :class:`RobotDescription` (:func:`load_description`): what a robot's body,
  drive and sensors are;
- :class:`CommandingSensorsError`: the base of every exception the library raises;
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
from .description import DescriptionError, RobotDescription, load_description
from .errors import CommandingSensorsError
from .frames import Behaviour, Frame, Reactor, Status, status_of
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

__all__ = [
    "Behaviour",
    "BumperState",
    "Client",
    "ClientDisconnected",
    "CollisionAvoidance",
    "Command",
    "CommandName",
    "CommandOutOfLimits",
    "CommandingSensor",
    "CommandingSensorsError",
    "ConfigError",
    "Control",
    "Decision",
    "DecisionTable",
    "DescriptionError",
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
    "Robot",
    "RobotDescription",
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
    "Status",
    "Submission",
    "Subscription",
    "Supervisor",
    "Telemetry",
    "UnknownClient",
    "Verdict",
    "World",
    "WorldError",
    "clock",
    "goal_in_odometry",
    "load_description",
    "sonar_angles",
    "status_of",
]
