"""Sensors at three levels (dumb, intelligent, commanding), logical sensors with
alternate programs and tolerances, and the four sonar logical sensors of reaction
control (LS-FRWD, LS-BKWD, LS-LEFT, LS-RIGHT)."""

from .errors import ConfigError
from .levels import (
    CommandingSensor,
    DumbSensor,
    IntelligentSensor,
    LookupTable,
    Measurement,
    Rule,
    Rules,
    infrared_sensor,
    sonar_sensor,
)
from .logical import (
    Classification,
    InputFailed,
    LogicalSensor,
    Output,
    Program,
    Range,
    SensorFailed,
    confidence,
)
from .sonar import (
    Distance,
    Distances,
    GroupConfig,
    ReactionConfig,
    ReactionSensors,
    SonarLogicalSensor,
)

__all__ = [
    "Classification",
    "CommandingSensor",
    "ConfigError",
    "Distance",
    "Distances",
    "DumbSensor",
    "GroupConfig",
    "InputFailed",
    "IntelligentSensor",
    "LogicalSensor",
    "LookupTable",
    "Measurement",
    "Output",
    "Program",
    "Range",
    "ReactionConfig",
    "ReactionSensors",
    "Rule",
    "Rules",
    "SensorFailed",
    "SonarLogicalSensor",
    "confidence",
    "infrared_sensor",
    "sonar_sensor",
]
