"""The virtual-time loop: plain asyncio timing code behaves as in real time, in the
same order at the same loop times, without waiting."""

from __future__ import annotations

import asyncio
import threading

import pytest

from commanding_sensors import clock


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
