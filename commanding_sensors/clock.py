"""Time modes: real time, or fast (virtual) time, chosen by one argument.

In **fast** mode the program runs on a :class:`VirtualEventLoop`: an ordinary
asyncio selector loop whose clock stands still while there is work to do and,
when every task is waiting, jumps straight to the next timer.  ``asyncio.sleep``,
``asyncio.timeout``, ``asyncio.wait_for`` and ``loop.call_later`` therefore behave
exactly as in real time, in the same order and at the same loop times, but a
10-minute experiment takes as long as its computation.  The clock starts at 0
(or at ``start``: any value works, ``time.time()`` included, because the clock
jumps to the next timer's deadline exactly rather than by a computed delay).

In **real** mode the program runs on asyncio's default loop.

Entry points::

    clock.run(main(), realtime=False)     # like asyncio.run
    clock.new_event_loop(realtime=False)  # a loop, e.g. for asyncio.Runner

Caveats of virtual time: real I/O (sockets, a serial port, threads finishing in an
executor) is still served, but time does not wait for it: if a timer is pending
and no I/O is ready at that instant, the clock jumps to the timer.  Use fast mode
with the simulated robot, not with real hardware.  With no timer pending and
nothing ready, the loop blocks on real I/O as any loop does.

pytest-asyncio (>= 1.1): put a ``pytest_asyncio_loop_factories`` hook in
``conftest.py`` returning ``{"virtual": VirtualEventLoop}`` (all async tests then
run in virtual time), or ``{"real": asyncio.new_event_loop, "virtual":
VirtualEventLoop}`` and pick per test with
``@pytest.mark.asyncio(loop_factories=["virtual"])``.  Without a hook, a plain test
can call ``clock.run(body())``.
"""

from __future__ import annotations

import asyncio
import math
import selectors
from collections.abc import Coroutine, Mapping
from typing import Any, TypeVar

T = TypeVar("T")

__all__ = ["VirtualEventLoop", "is_virtual", "new_event_loop", "run"]


class _VirtualSelector(selectors.BaseSelector):
    """A real selector that never waits when a timer is pending: it polls, and if
    nothing is ready it moves the virtual clock to the earliest timer instead."""

    def __init__(self, loop: VirtualEventLoop) -> None:
        self._real = selectors.DefaultSelector()
        self._loop = loop

    def register(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj: Any) -> selectors.SelectorKey:
        return self._real.unregister(fileobj)

    def modify(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.modify(fileobj, events, data)

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        if timeout is None:  # no timer pending: wait for real I/O, as any loop would
            return self._real.select(None)
        events = self._real.select(0)
        if not events:
            self._loop._advance_to_next_timer()
        return events

    def close(self) -> None:
        self._real.close()

    def get_map(self) -> Mapping[Any, selectors.SelectorKey]:
        return self._real.get_map()


class VirtualEventLoop(asyncio.SelectorEventLoop):
    """An asyncio loop on virtual time (see the module docstring)."""

    def __init__(self, start: float = 0.0) -> None:
        self._virtual_now = float(start)
        super().__init__(_VirtualSelector(self))

    def time(self) -> float:
        return self._virtual_now

    def _advance_to_next_timer(self) -> None:
        """Nothing is ready: move the clock to the earliest timer's deadline, exactly.

        Adding the select timeout (asyncio computes it as ``when - now``) can land an
        ulp short of ``when``; once the clock is past 2**24 s an ulp exceeds asyncio's
        clock resolution, the timer never comes due and the loop spins for ever.  So
        the clock goes to the timer's own ``when``, or one ulp past it where ``when``
        plus the resolution rounds back to ``when`` (at 1e15 s an ulp is 1/8 s, and a
        short sleep's deadline rounds to the present).
        """
        if getattr(self, "_ready", None) or getattr(self, "_stopping", False):
            return  # the zero timeout was for work to do, not for a timer
        scheduled: list[asyncio.TimerHandle] = getattr(self, "_scheduled", [])
        if not scheduled:
            return
        now = max(self._virtual_now, scheduled[0].when())
        resolution: float = getattr(self, "_clock_resolution", 1e-9)
        if not scheduled[0].when() < now + resolution:  # asyncio's test for a due timer
            now = math.nextafter(now, math.inf)
        self._virtual_now = now


def is_virtual(loop: asyncio.AbstractEventLoop | None = None) -> bool:
    """Whether ``loop`` (default: the running loop) runs on virtual time."""
    return isinstance(loop or asyncio.get_running_loop(), VirtualEventLoop)


def new_event_loop(realtime: bool = False) -> asyncio.AbstractEventLoop:
    """A new event loop: asyncio's default one (``realtime``) or a virtual one."""
    return asyncio.new_event_loop() if realtime else VirtualEventLoop()


def run(main: Coroutine[Any, Any, T], *, realtime: bool = False, debug: bool | None = None) -> T:
    """Run ``main`` to completion on a new loop, like :func:`asyncio.run`:
    in real time, or in virtual (fast) time when ``realtime`` is false."""
    with asyncio.Runner(debug=debug, loop_factory=lambda: new_event_loop(realtime)) as runner:
        return runner.run(main)
