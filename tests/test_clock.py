"""The virtual-time loop: plain asyncio timing code behaves as in real time, in the
same order at the same loop times, without waiting."""

from __future__ import annotations

import asyncio
import itertools
import math
import threading
import time
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

import pytest

from commanding_sensors import clock

T = TypeVar("T")


def test_run_returns_the_result_on_a_virtual_loop_starting_at_zero() -> None:
    async def main() -> tuple[bool, float]:
        return clock.is_virtual(), asyncio.get_running_loop().time()

    assert clock.run(main()) == (True, 0.0)
    assert clock.run(main(), realtime=True)[0] is False


def test_long_sleeps_jump_and_concurrent_sleepers_wake_in_order() -> None:
    woke: list[tuple[str, float]] = []

    async def sleeper(name: str, delay: float) -> None:
        await asyncio.sleep(delay)
        woke.append((name, asyncio.get_running_loop().time()))

    async def main() -> None:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(sleeper("late", 600.0))
            tg.create_task(sleeper("early", 0.25))
            tg.create_task(sleeper("middle", 60.0))

    clock.run(main())
    assert woke == [("early", 0.25), ("middle", 60.0), ("late", 600.0)]


def test_timeouts_fire_at_their_virtual_deadline() -> None:
    async def main() -> float:
        loop = asyncio.get_running_loop()
        with pytest.raises(TimeoutError):
            async with asyncio.timeout(5.0):
                await asyncio.sleep(3600.0)
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(asyncio.Event().wait(), timeout=2.0)
        return loop.time()

    assert clock.run(main()) == pytest.approx(7.0)


def test_call_later_and_events_between_tasks() -> None:
    async def main() -> list[float]:
        loop = asyncio.get_running_loop()
        event = asyncio.Event()
        times: list[float] = []
        loop.call_later(1.5, event.set)
        loop.call_later(0.5, lambda: times.append(loop.time()))
        await event.wait()
        times.append(loop.time())
        return times

    assert clock.run(main()) == [0.5, 1.5]


def test_threads_and_executors_still_complete() -> None:
    async def main() -> int:
        loop = asyncio.get_running_loop()
        done = asyncio.Event()
        threading.Thread(target=lambda: loop.call_soon_threadsafe(done.set)).start()
        await done.wait()  # no timer pending: the loop waits for the thread
        return await loop.run_in_executor(None, sum, [1, 2, 3])

    assert clock.run(main()) == 6


def test_new_event_loop_picks_the_mode() -> None:
    for realtime, virtual in ((True, False), (False, True)):
        loop = clock.new_event_loop(realtime=realtime)
        try:
            assert clock.is_virtual(loop) is virtual
        finally:
            loop.close()


# Past 2**24 s a float's ulp exceeds asyncio's clock resolution; at 1e15 s it is 1/8 s.
STARTS = [0.0, 2.0**24, 2.0**40, time.time(), 1e15]


def _run_from(start: float, main: Callable[[], Coroutine[Any, Any, T]]) -> T:
    """``main()`` on a virtual loop starting at ``start``, in a thread so that a loop
    that spins for ever fails the test instead of hanging the suite."""
    results: list[T] = []

    def body() -> None:
        with asyncio.Runner(loop_factory=lambda: clock.VirtualEventLoop(start)) as runner:
            results.append(runner.run(main()))

    thread = threading.Thread(target=body, daemon=True)
    thread.start()
    thread.join(timeout=120.0)  # a guard against a livelock, not a timing assertion
    assert results, f"the virtual loop starting at {start!r} did not finish"
    return results[0]


@pytest.mark.parametrize("start", STARTS)
def test_short_sleeps_advance_the_clock_from_any_start(start: float) -> None:
    async def main() -> list[float]:
        loop = asyncio.get_running_loop()
        times = [loop.time()]
        for _ in range(100):
            await asyncio.sleep(0.01)
            times.append(loop.time())
        return times

    times = _run_from(start, main)
    assert times[0] == start
    # Each sleep ends no earlier than asked and at most an ulp or two later (the
    # deadline itself is rounded to the clock's precision at this magnitude).
    slack = 2 * math.ulp(start + 2.0)
    for before, after in itertools.pairwise(times):
        assert before + 0.01 - slack <= after <= before + 0.01 + slack
        assert after > before


@pytest.mark.parametrize("start", STARTS)
def test_timers_fire_in_order_from_any_start(start: float) -> None:
    async def main() -> tuple[list[str], float]:
        loop = asyncio.get_running_loop()
        woke: list[str] = []

        async def sleeper(name: str, delay: float) -> None:
            await asyncio.sleep(delay)
            woke.append(name)

        async with asyncio.TaskGroup() as tg:
            tg.create_task(sleeper("late", 600.0))
            tg.create_task(sleeper("early", 0.25))
            tg.create_task(sleeper("middle", 60.0))
            with pytest.raises(TimeoutError):
                async with asyncio.timeout(3.0):
                    await asyncio.Event().wait()
        return woke, loop.time() - start

    woke, elapsed = _run_from(start, main)
    assert woke == ["early", "middle", "late"]
    assert elapsed == pytest.approx(600.0, abs=2 * math.ulp(start + 600.0))
