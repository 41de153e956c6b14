"""Experiments 1, 2 and 3 with ``--model p3dx`` over the ARCOS emulator, on TCP and
on a pty, in real time, seed 1, with the same client code as on the simulator
(``--robot pioneer:...``): each succeeds.

The three runs of a transport go side by side on one event loop (each with its
own simulator, emulator, driver, server and clients), so a test takes as long as
the longest run, not the sum.  Not all six at once: on a busy 2-core machine six
real-time simulators in one process fell behind the firmware's 1 s sonar timeout."""

from __future__ import annotations

import asyncio

import pytest

from commanding_sensors import clock
from commanding_sensors.description import load_description
from commanding_sensors.pioneer import serve
from commanding_sensors.sim import SimulatedRobot, World
from commanding_sensors.tooling.runner import Experiment, RunResult, run, summary
from examples import experiment1, experiment2, experiment3

EXPERIMENTS = (experiment1.EXPERIMENT, experiment2.EXPERIMENT, experiment3.EXPERIMENT)
SEED = 1


async def over_arcos(experiment: Experiment, transport: str) -> RunResult:
    """``experiment`` on the emulator's simulated P3-DX, over ``transport``."""
    world = World.from_toml(experiment.world)
    robot = SimulatedRobot(world, seed=SEED, realtime=True, description=load_description("p3dx"))
    tcp = ("127.0.0.1", 0) if transport == "tcp" else None
    async with robot, serve(robot, tcp) as served:
        return await run(
            experiment, seed=SEED, robot=f"pioneer:{served.path}", model="p3dx", realtime=True
        )


@pytest.mark.parametrize("transport", ["tcp", "pty"])
def test_experiments_1_2_3_succeed_over_arcos(transport: str) -> None:
    async def all_runs() -> list[tuple[str, RunResult]]:
        runs = [(e, transport) for e in EXPERIMENTS]
        async with asyncio.TaskGroup() as tasks:
            started = [tasks.create_task(over_arcos(e, t)) for e, t in runs]
        return [(f"{e.name} over {t}", s.result()) for (e, t), s in zip(runs, started, strict=True)]

    results = clock.run(all_runs(), realtime=True)
    failed = {name: summary(r) for name, r in results if not r.success}
    assert not failed, failed
    for _, result in results:
        assert result.trace.header.robot.startswith("pioneer:")
        assert result.trace.verdicts
