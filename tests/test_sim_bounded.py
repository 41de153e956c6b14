"""A long run keeps its structures bounded: experiment 1's parts (simulated robot
with a bounded telemetry, server, sensing hub, collision avoidance, navigator)
driving for many minutes of virtual time, the robot put back at the start from
the far room, as ``benchmarks.memory`` runs them.  Checked by sizes, not memory."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable

import numpy as np

from benchmarks.memory import TELEMETRY_LIMIT, WORLD, Parts, keep_driving
from commanding_sensors import clock
from commanding_sensors.sim import World
from commanding_sensors.sim.geometry import SegmentGrid

SECONDS = 600.0


def sizes(parts: Parts) -> dict[str, int]:
    loop = asyncio.get_running_loop()
    scheduled: list[asyncio.TimerHandle] = getattr(loop, "_scheduled", [])
    return {
        "telemetry": len(parts.robot.telemetry.records),
        "history": len(parts.robot._history),
        "grid cache": len(parts.world.grid._cache),
        "subscribers": len(parts.hub._subscribers),
        "decisions": len(parts.server.history),
        "timers": len([t for t in scheduled if not t.cancelled()]),
        "tasks": len(asyncio.all_tasks()),
    }


def run(sample: Callable[[float, Parts], None]) -> Parts:
    return clock.run(keep_driving(SECONDS, every=SECONDS / 6, sample=sample))


def test_a_long_run_keeps_its_structures_bounded() -> None:
    seen: list[dict[str, int]] = []
    parts = run(lambda t, parts: seen.append(sizes(parts)))
    assert parts.hub.frames > SECONDS / 0.35  # it kept sensing the whole time
    late = seen[len(seen) // 2 :]
    for size in late:
        assert size["telemetry"] == TELEMETRY_LIMIT
        assert parts.robot._history.maxlen is not None
        assert size["history"] <= parts.robot._history.maxlen
        assert size["subscribers"] == 2
        assert size["decisions"] <= parts.server.config.history_size
        assert size["timers"] <= 8 and size["tasks"] == late[0]["tasks"]
    # The grid's cache fills once per cell visited and query radius: the same
    # cells lap after lap.
    (x0, y0), (x1, y1) = parts.world.segments.a.min(axis=0), parts.world.segments.a.max(axis=0)
    cells = math.ceil(x1 - x0 + 2) * math.ceil(y1 - y0 + 2)
    assert late[-1]["grid cache"] <= 8 * cells
    assert parts.robot.telemetry.dropped > 0


def test_the_segment_grid_keeps_at_most_its_cache_size_and_answers_alike() -> None:
    world = World.from_toml(WORLD)
    small = SegmentGrid(world.segments, cache_size=16)
    rng = np.random.default_rng(5)
    for x, y, r in zip(
        rng.uniform(0, 30, 500), rng.uniform(0, 2.4, 500), rng.choice([0.5, 4.0], 500), strict=True
    ):
        got = small.near(float(x), float(y), float(r)).index
        assert np.array_equal(got, world.grid.near(float(x), float(y), float(r)).index)
        assert len(small._cache) <= 16
