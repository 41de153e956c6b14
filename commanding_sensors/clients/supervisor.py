"""The supervisor: a higher-level controller that selects the active clients and
changes their priorities at run time (the paper's conclusion).

:Reads: each frame, only to test the current phase's end condition.
:Commands: none.  It attaches and detaches clients on the sensing hub and calls
    :meth:`Server.set_priority`.

Its logic is data: an ordered list of :class:`Phase` (a name, the clients active
with their priorities, and a condition that ends it, a pure function of the frame).
Entering a phase attaches the clients it adds, detaches those it drops (their
``on_detach`` is called) and re-prioritises those it keeps.  Attaching the
supervisor enters the first phase; detaching it (or closing the hub) detaches the
clients it attached.  A phase may end on a client's status
(``until=lambda frame: finder.status is Status.SUCCEEDED``).  :class:`Halt` is a
client that stops the robot.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from ..commands import Command
from ..frames import Behaviour, Frame, Reactor
from ..sensing import Attached, SensorHub

__all__ = ["PRIORITY", "Halt", "Phase", "Supervisor"]

logger = logging.getLogger("commanding_sensors.supervisor")

PRIORITY = 10
NAME = "Supervisor"


@dataclass(frozen=True)
class Phase:
    """``clients``: name -> priority of the clients active in this phase; ``until``
    ends it (``None``: the last phase, it never ends)."""

    name: str
    clients: Mapping[str, int]
    until: Callable[[Frame], bool] | None = None
    note: str = field(default="", compare=False)


class Halt:
    """A client that commands STOP on every frame."""

    def __init__(self, name: str = "Halt", priority: int = 2) -> None:
        self.name = name
        self.priority = priority
        self.command = Command.stop()

    def react(self, frame: Frame) -> Command | None:
        return self.command


class Supervisor(Behaviour):
    """Runs ``phases`` in order over the clients in ``registry`` (name -> reactor).

    Attach it like any client (``hub.attach(supervisor)``) after creating it with
    the hub; it enters the first phase then.  ``on_phase(phase)`` is called on
    each change (for printing).
    """

    def __init__(
        self,
        hub: SensorHub,
        registry: Mapping[str, Reactor],
        phases: Sequence[Phase],
        on_phase: Callable[[Phase], None] | None = None,
        name: str = NAME,
        priority: int = PRIORITY,
    ) -> None:
        for phase in phases:
            unknown = set(phase.clients) - set(registry)
            if unknown:
                raise ValueError(f"phase {phase.name!r}: no client named {sorted(unknown)}")
        if not phases:
            raise ValueError("a supervisor needs at least one phase")
        self.hub = hub
        self.registry = dict(registry)
        self.phases = tuple(phases)
        self.on_phase = on_phase
        self.name = name
        self.priority = priority
        self.active: dict[str, Attached] = {}
        self.index = -1
        self.history: list[tuple[float, str]] = []

    def on_attach(self) -> None:
        """Called when attached, before the supervisor's own client connects: it
        enters the first phase (attaching that phase's clients)."""
        self._enter(0, asyncio.get_running_loop().time())

    def on_detach(self) -> None:
        """Called when detached or when the hub closes: it detaches every client it
        attached, last attached first."""
        while self.active:
            _, attached = self.active.popitem()
            attached.detach()

    @property
    def phase(self) -> Phase:
        return self.phases[self.index]

    def _enter(self, index: int, time: float) -> None:
        self.index = index
        phase = self.phases[index]
        self.history.append((time, phase.name))
        logger.info("Supervisor: phase %s", phase.name)
        for name in [n for n in self.active if n not in phase.clients]:
            self.active.pop(name).detach()
        for name, priority in phase.clients.items():
            if name in self.active:
                if self.active[name].client.priority != priority:
                    self.hub.server.set_priority(name, priority)
            else:
                self.active[name] = self.hub.attach(
                    self.registry[name], name=name, priority=priority
                )
        if self.on_phase is not None:
            self.on_phase(phase)

    def react(self, frame: Frame) -> Command | None:
        until = self.phase.until
        if until is not None and self.index + 1 < len(self.phases) and until(frame):
            self._enter(self.index + 1, frame.time)
        return None
