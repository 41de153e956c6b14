"""Logical sensors (Henderson and Shilcrat's idea, as the paper uses it).

A :class:`LogicalSensor` has a name, a program over its inputs (physical sensors
or other logical sensors) and outputs that carry a tolerance.  It can have
alternate programs: when the primary's inputs fail (no echo where one is needed,
a reading stuck or out of range, a sensor that stopped answering), the next
program is tried, and the :class:`Output` says which program produced it, that
it is a fallback, and why the earlier ones failed.

A program is a function of the sensing task's frame that returns its value and a
note (``""`` if nothing to say) or raises :class:`InputFailed` naming the input.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

from ..errors import CommandingSensorsError
from ..frames import Frame

__all__ = [
    "Classification",
    "InputFailed",
    "LogicalSensor",
    "Output",
    "Program",
    "Range",
    "SensorFailed",
    "confidence",
]

V = TypeVar("V")


class InputFailed(CommandingSensorsError):
    """A program cannot run on this frame: the message names the failed input."""


class SensorFailed(CommandingSensorsError, RuntimeError):
    """Every program of a logical sensor failed on this frame."""


@dataclass(frozen=True, slots=True)
class Range:
    """A distance with its tolerance: ``value`` (m; ``inf``: nothing within reach)
    and its standard uncertainty ``sigma`` (m)."""

    value: float
    sigma: float


@dataclass(frozen=True, slots=True)
class Classification:
    """A class label with its confidence (0.5: a coin toss, 1: certain)."""

    label: str
    confidence: float


def confidence(margin: float, sigma: float) -> float:
    """The probability that a reading ``margin`` away from a threshold (with
    Gaussian uncertainty ``sigma``) is truly on the side it reads."""
    if sigma <= 0 or math.isinf(margin):
        return 1.0
    return 0.5 * (1.0 + math.erf(abs(margin) / (sigma * math.sqrt(2.0))))


@dataclass(frozen=True, slots=True)
class Program(Generic[V]):
    """A named program over named inputs; ``run(frame) -> (value, note)``."""

    name: str
    inputs: tuple[str, ...]
    run: Callable[[Frame], tuple[V, str]]


@dataclass(frozen=True, slots=True)
class Output(Generic[V]):
    """What a logical sensor reports for one frame."""

    sensor: str
    value: V
    program: str
    """the program that produced it"""
    fallback: bool
    """True when it is not the first (primary) program"""
    note: str
    """why earlier programs failed, and what the program has to say"""
    time: float


class LogicalSensor(Generic[V]):
    """``name``, and ``programs`` in order of preference: the first is the primary,
    the others are alternates tried when it fails on a frame."""

    def __init__(self, name: str, programs: Sequence[Program[V]]) -> None:
        if not programs:
            raise ValueError(f"logical sensor {name!r}: needs at least one program")
        self.name = name
        self.programs = tuple(programs)
        self.last: Output[V] | None = None

    @property
    def inputs(self) -> tuple[str, ...]:
        """The primary program's inputs."""
        return self.programs[0].inputs

    def read(self, frame: Frame) -> Output[V]:
        """Run the first program that can run on ``frame``; raise
        :class:`SensorFailed` (naming every failure) if none can."""
        failures: list[str] = []
        for index, program in enumerate(self.programs):
            try:
                value, note = program.run(frame)
            except InputFailed as failure:
                failures.append(f"{program.name}: {failure}")
                continue
            if failures:
                note = "; ".join([*failures, note] if note else failures)
            out = Output(self.name, value, program.name, index > 0, note, frame.time)
            self.last = out
            return out
        raise SensorFailed(f"{self.name}: every program failed: {'; '.join(failures)}")

    def __repr__(self) -> str:
        return f"LogicalSensor({self.name!r}, programs={[p.name for p in self.programs]})"
