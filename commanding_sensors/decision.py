"""The server's decision, as a pure function.

Given the commands pending together, the clock, the locks in force and a seeded
random source for ties, :func:`decide` says which command wins and what becomes of
every other one.  The arbiter task (``server.py``) only feeds it and carries out
its result, so the rules can be read and tested here alone:

1. a command older than its time-to-live is **expired**;
2. a command below a lock's priority (a larger number) is **refused**, and so is a
   motion command while an emergency exit is engaged;
3. of the rest, the highest priority (the smallest number) **wins**; a tie is
   broken by the random source (arbitrary but reproducible with a seed);
4. every other remaining command is **rejected**: cleared, never executed later.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Generic, Protocol, TypeVar

from .commands import Command


class Candidate(Protocol):
    """What the decision needs to know of a pending command."""

    @property
    def priority(self) -> int: ...

    @property
    def submitted_at(self) -> float: ...

    @property
    def command(self) -> Command: ...


C = TypeVar("C", bound=Candidate)


@dataclass(slots=True)
class Choice(Generic[C]):
    """The outcome of one decision; every candidate is in exactly one field."""

    winner: C | None = None
    rejected: list[C] = field(default_factory=list)
    expired: list[C] = field(default_factory=list)
    refused: list[C] = field(default_factory=list)


def refuses(command: Command, priority: int, lock: int | None, emergency: bool) -> bool:
    """True if the locks in force refuse this command.

    ``lock`` is the highest-priority lock engaged (``None``: none); it refuses every
    command of lower priority, i.e. a larger number.  While ``emergency`` is true
    (an emergency exit is engaged) every motion command is refused.
    """
    if emergency and command.is_motion:
        return True
    return lock is not None and priority > lock


def decide(
    pending: Sequence[C],
    *,
    now: float,
    lock: int | None,
    emergency: bool,
    rng: random.Random,
    default_ttl: float | None = None,
) -> Choice[C]:
    """Decide among ``pending``; see the module's docstring for the rules."""
    choice: Choice[C] = Choice()
    best: list[C] = []
    best_priority = 1 << 30
    locked = lock is not None or emergency  # else nothing is refused: spare the calls
    for candidate in pending:
        command = candidate.command
        ttl = command.ttl if command.ttl is not None else default_ttl
        if ttl is not None and now - candidate.submitted_at > ttl:
            choice.expired.append(candidate)
        elif locked and refuses(command, candidate.priority, lock, emergency):
            choice.refused.append(candidate)
        elif candidate.priority < best_priority:
            choice.rejected.extend(best)
            best = [candidate]
            best_priority = candidate.priority
        elif candidate.priority == best_priority:
            best.append(candidate)
        else:
            choice.rejected.append(candidate)
    if len(best) == 1:
        choice.winner = best[0]
    elif best:
        index = rng.randrange(len(best))
        choice.winner = best[index]
        choice.rejected.extend(best[:index] + best[index + 1 :])
    return choice
