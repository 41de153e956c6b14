"""Your own behaviour: a client that stops the robot when something is close ahead.

The README's "Write your own behaviour" in one file: a client (``FrontStop``, a
:class:`~commanding_sensors.frames.Behaviour`) competing with the simple
navigator in experiment 2's room, run by the experiment runner, so it has every
option (``--seed``, ``--plot``, ``--trace``, ``--world``, ...) and writes a trace
and a figure.  The same client from the command line or a run file::

    python -m examples.front_stop
    python -m examples.experiment1 \\
        --client commanding_sensors.examples.front_stop:FrontStop:5 distance=0.3
    python -m commanding_sensors run examples/runs/front_stop.toml
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from commanding_sensors import Behaviour, Command, Frame, Navigator, Status, World
from commanding_sensors.frames import Reactor
from commanding_sensors.tooling.runner import Experiment, RunResult, main

WORLD = Path(__file__).parent / "worlds" / "wall_between.toml"


class FrontStop(Behaviour):
    """Commands STOP while something is within ``distance`` m straight ahead.

    Reads the two sonars that look ahead (``ranges[0]``, +7.5 degrees, and
    ``ranges[-1]``, -7.5 degrees; a range is measured from the sonar ring, 0.25 m
    out from the robot's centre), once a sensing cycle (one sonar scan, every
    0.3 s).  Succeeds once it has stopped the robot.
    """

    def __init__(self, distance: float = 0.5, name: str = "Front Stop", priority: int = 2) -> None:
        if not (math.isfinite(distance) and distance > 0):
            raise ValueError(f"distance: a number of metres above 0, got {distance!r}")
        self.distance = distance
        self.name = name
        self.priority = priority
        self.on_attach()

    def on_attach(self) -> None:
        """Called by ``hub.attach``, before the first frame: start afresh."""
        self.status = Status.RUNNING

    def react(self, frame: Frame) -> Command | None:
        """Called once a sensing cycle with its frame; ``None``: nothing to say."""
        if frame.sonar is None:
            return None  # the sonar read failed (frame.errors says why)
        ahead = min(frame.sonar.ranges[0], frame.sonar.ranges[-1])
        if ahead < self.distance:
            self.status = Status.SUCCEEDED
            return Command.stop()
        return None


def clients(world: World) -> list[Reactor]:
    return [FrontStop(), Navigator()]


def check(result: RunResult) -> list[str]:
    return [f"{result.collisions} collisions"] if result.collisions else []


EXPERIMENT = Experiment(
    name="front_stop",
    title="Your own client: a front stop competing with the navigator",
    world=WORLD,
    clients=clients,
    duration=30.0,
    check=check,
)

if __name__ == "__main__":
    sys.exit(main(EXPERIMENT))
