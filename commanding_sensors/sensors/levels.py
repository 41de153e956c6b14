"""The three levels of a sensor (the paper's central idea).

- A **dumb sensor** returns raw readings R: :class:`DumbSensor`, whose readings are
  :class:`Measurement` (a value with its time and its uncertainty).
- An **intelligent sensor** applies ``T: R -> E`` and returns events:
  :class:`IntelligentSensor`.
- A **commanding sensor** also applies ``F: E -> A`` and submits the resulting
  commands to the server as a client: :class:`CommandingSensor`.

``T`` and ``F`` are any callables, so each can be a closed-form function, a lookup
table given as data (:class:`LookupTable`) or an ordered list of condition ->
action rules (:class:`Rules`), interchangeably::

    near = IntelligentSensor("near-0", sonar_sensor(0), lambda m: m.value < 0.5)
    stop_if_near = CommandingSensor(
        "stopper", near, LookupTable({True: Command.stop(), False: None}), priority=2
    )

Readings come from the one sensing task (:class:`~commanding_sensors.sensing.SensorHub`),
never from polling the robot: a sensor here is a function of the published
:class:`~commanding_sensors.sensing.Frame`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from ..commands import Command
from ..frames import Frame

__all__ = [
    "CommandingSensor",
    "DumbSensor",
    "IntelligentSensor",
    "LookupTable",
    "Measurement",
    "Rule",
    "Rules",
    "infrared_sensor",
    "sonar_sensor",
]

X = TypeVar("X")
Y = TypeVar("Y")
K = TypeVar("K", bound=Hashable)
R = TypeVar("R")
E = TypeVar("E")

SONAR_ACCURACY = 0.01
"""Relative accuracy of a sonar reading (Polaroid 6500: about 1 % of the reading)."""
INFRARED_SIGMA = 0.02
"""m, the infrared sensors' uncertainty."""


@dataclass(frozen=True, slots=True)
class Measurement:
    """A raw reading: ``value`` (m; ``inf`` = nothing sensed), when, and its standard
    uncertainty ``sigma`` (m).  ``source`` names the physical sensor."""

    source: str
    value: float
    time: float
    sigma: float


class DumbSensor(Generic[R]):
    """Returns raw readings: ``read(frame)`` picks this sensor's reading out of the
    sensing task's frame (``None`` if the frame has none, e.g. the ring failed)."""

    def __init__(self, name: str, read: Callable[[Frame], R | None]) -> None:
        self.name = name
        self._read = read

    def read(self, frame: Frame) -> R | None:
        return self._read(frame)

    def __repr__(self) -> str:
        return f"DumbSensor({self.name!r})"


def sonar_sensor(index: int) -> DumbSensor[Measurement]:
    """Sonar ``index`` of the ring as a dumb sensor (uncertainty 1 % of the reading)."""

    def read(frame: Frame) -> Measurement | None:
        scan = frame.sonar
        if scan is None:
            return None
        r = scan.ranges[index]
        sigma = SONAR_ACCURACY * r if math.isfinite(r) else math.inf
        return Measurement(f"sonar {index}", r, scan.times[index], sigma)

    return DumbSensor(f"sonar {index}", read)


def infrared_sensor(index: int) -> DumbSensor[Measurement]:
    """Infrared sensor ``index`` as a dumb sensor."""

    def read(frame: Frame) -> Measurement | None:
        scan = frame.infrared
        if scan is None:
            return None
        return Measurement(f"infrared {index}", scan.ranges[index], scan.time, INFRARED_SIGMA)

    return DumbSensor(f"infrared {index}", read)


class LookupTable(Generic[X, Y]):
    """A function given as data: ``entries[key(x)]`` (``key`` defaults to ``x``
    itself).  A key not in the table gives ``default`` if one was given, else a
    ``KeyError`` that names the key."""

    _NO_DEFAULT: object = object()

    def __init__(
        self,
        entries: Mapping[Hashable, Y],
        key: Callable[[X], Hashable] | None = None,
        default: Y | object = _NO_DEFAULT,
        name: str = "table",
    ) -> None:
        self.entries = dict(entries)
        self.key = key
        self.default = default
        self.name = name

    def __call__(self, x: X) -> Y:
        k = self.key(x) if self.key is not None else x
        try:
            return self.entries[k]
        except KeyError:
            if self.default is LookupTable._NO_DEFAULT:
                raise KeyError(f"{self.name}: no entry for {k!r}") from None
            return self.default  # type: ignore[return-value]


@dataclass(frozen=True, slots=True)
class Rule(Generic[X, Y]):
    """``when(x)`` holds -> ``then`` (a value, or a function of ``x``)."""

    name: str
    when: Callable[[X], bool]
    then: Y | Callable[[X], Y]


class Rules(Generic[X, Y]):
    """A small rule engine: the first rule whose condition holds gives the result;
    none holds -> ``default``.  :attr:`fired` names the rule that gave the last
    result (``None``: the default)."""

    def __init__(self, rules: Sequence[Rule[X, Y]], default: Y) -> None:
        self.rules = tuple(rules)
        self.default = default
        self.fired: str | None = None

    def __call__(self, x: X) -> Y:
        for rule in self.rules:
            if rule.when(x):
                self.fired = rule.name
                then = rule.then
                return then(x) if callable(then) else then
        self.fired = None
        return self.default


class IntelligentSensor(Generic[R, E]):
    """A sensor that returns events: ``sense(frame) = T(read(frame))``.  ``read`` is a
    dumb sensor's ``read`` (or any function of the frame); when it has no reading,
    ``sense`` returns ``None``."""

    def __init__(
        self,
        name: str,
        read: DumbSensor[R] | Callable[[Frame], R | None],
        transform: Callable[[R], E],
    ) -> None:
        self.name = name
        self._read = read.read if isinstance(read, DumbSensor) else read
        self.transform = transform

    def sense(self, frame: Frame) -> E | None:
        raw = self._read(frame)
        return None if raw is None else self.transform(raw)

    def __repr__(self) -> str:
        return f"IntelligentSensor({self.name!r})"


class CommandingSensor(Generic[E]):
    """A sensor that issues commands: ``react(frame) = F(sense(frame))``, submitted to
    the server as a client at ``priority`` by
    :meth:`~commanding_sensors.sensing.SensorHub.attach`.  ``F`` returns ``None``
    for no command."""

    def __init__(
        self,
        name: str,
        sense: IntelligentSensor[Any, E] | Callable[[Frame], E | None],
        act: Callable[[E], Command | None],
        priority: int,
    ) -> None:
        self.name = name
        self._sense = sense.sense if isinstance(sense, IntelligentSensor) else sense
        self.act = act
        self.priority = priority

    def react(self, frame: Frame) -> Command | None:
        event = self._sense(frame)
        return None if event is None else self.act(event)

    def __repr__(self) -> str:
        return f"CommandingSensor({self.name!r}, priority={self.priority})"
