"""The door finder: a commanding sensor that finds an open door in a hallway's side
wall from the sonar readings and steers the robot through it.

:Reads: each frame's sonar scan (the side sonars: those of the left and right
    quarters of the robot's description, 3..8 and 15..20 on the LABMATE) and the
    robot's state (odometry, motion).
:Commands: at priority **5** (between collision avoidance and the navigator), once
    a door is confirmed: GO-BKWD / GO-FRWD slowly until abeam of the door's
    centre, STOP, TURN-LEFT / TURN-RIGHT towards it (to 90 degrees off the
    hallway, in steps of ``max_turn``), then GO-FRWD for ``through_distance``.
    Before a door is confirmed, and after passing one, it issues nothing.
:Status: succeeded once through a door (its phases: :class:`DoorPhase`, their
    transitions in :data:`TRANSITIONS`); detached on its way, it gives that door up.

How a door is found (:class:`GapDetector`, pure, no server)
-----------------------------------------------------------
The hallway runs along the odometry's x axis (the heading at the last RESET).
Each side's wall line is the running median of the side's perpendicular echoes
(the two sonars of the side looking nearest to square on).
A side sonar whose reading is *deep* (farther than the wall could be along its
cone, by ``depth``; no echo counts as deep) saw through the wall line: the part
of the wall line its cone covers (the rays that could have echoed from the wall,
within the sonar's critical angle) is open.  Open evidence is counted in 5 cm
cells along x, at most once per scan.  A door is a run of cells each seen open in
at least ``confirmations`` scans, between ``min_width`` and ``max_width`` long,
reported once the robot is ``settle`` past its middle (so the run is complete).
A reading at an odd moment (noise, a specular miss) marks a few cells once; it
does not make a run of confirmed cells.  Scans fired while turning or with the
heading more than ``max_heading`` off the hallway are not used.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from ..commands import Command
from ..description import (
    DescriptionError,
    RobotDescription,
    Sector,
    SensorKind,
    load_description,
)
from ..frames import Behaviour, Frame, Status
from ..robot import Motion, Pose, RobotState, SonarScan

__all__ = [
    "PRIORITY",
    "TRANSITIONS",
    "Door",
    "DoorFinder",
    "DoorFinderConfig",
    "DoorPhase",
    "GapDetector",
]

PRIORITY = 5
NAME = "Door Finder"

CELL = 0.05


def _perpendicular(
    description: RobotDescription, sonars: tuple[int, ...], side: int
) -> tuple[int, ...]:
    """The two of ``sonars`` looking nearest to square on to the ``side`` wall."""
    square = 90.0 * side

    def off(i: int) -> float:
        return abs(math.remainder(description.sonars[i].bearing_deg - square, 360.0))

    return tuple(sorted(sorted(sonars, key=lambda i: (off(i), i))[:2]))


def _polar(x: float, y: float, bearing: float) -> tuple[float, float]:
    """``(radius, angle)`` of a sonar's place around the centre.  A sonar on a
    ring, on its own bearing's line, is placed by that bearing (to the nanometre),
    so the LABMATE's ring reads as it always has: 0.25 m at each sonar's bearing."""
    angle = math.atan2(y, x)
    radius = round(math.hypot(x, y), 9)
    if abs(math.remainder(angle - bearing, math.tau)) < 1e-9:
        angle = bearing
    return radius, angle


class DoorFinderConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    depth: Annotated[float, Field(gt=0)] = 0.6
    """m beyond the wall for a reading to count as seeing through it"""
    confirmations: Annotated[int, Field(ge=1)] = 3
    min_width: Annotated[float, Field(gt=0)] = 0.6
    max_width: Annotated[float, Field(gt=0)] = 2.5
    settle: Annotated[float, Field(ge=0)] = 0.3
    """m past a door's middle before it is reported"""
    max_heading: Annotated[float, Field(gt=0, le=45)] = 12.0
    """degrees off the hallway axis beyond which scans are not used"""
    cone_half_width: Annotated[float, Field(gt=0, lt=90)] | None = None
    """degrees; ``None``: half the widest side sonar's cone (15 on the LABMATE)"""
    critical_angle: Annotated[float, Field(gt=0, le=90)] = 40.0
    """the sonar model: a ray further than this from a surface's normal gets no echo"""
    wall_samples: Annotated[int, Field(ge=1)] = 15
    memory: Annotated[float, Field(gt=0)] = 15.0
    """m: open evidence (and a reported door's cells) further than this behind the
    robot is forgotten, so that a long run keeps a bounded memory"""
    keep_doors: Annotated[int, Field(ge=1)] = 100
    """the doors found that ``doors`` keeps (the latest)"""
    steer: bool = True
    """False: only find doors (``doors``), never command"""
    align_speed: Annotated[float, Field(gt=0)] = 0.1
    align_tolerance: Annotated[float, Field(gt=0)] = 0.03
    max_turn: Annotated[float, Field(gt=0, le=180)] = 45.0
    """degrees per TURN towards the door (a long turn would look idle to the deadman)"""
    turn_tolerance: Annotated[float, Field(gt=0)] = 3.0
    through_speed: Annotated[float, Field(gt=0)] = 0.2
    through_distance: Annotated[float, Field(gt=0)] = 1.8


@dataclass(frozen=True, slots=True)
class Door:
    """A door found: ``side`` (``"left"`` / ``"right"`` of the hallway axis), the
    x of its centre and its width as seen (odometry frame), the wall line's y."""

    side: str
    centre: float
    width: float
    wall: float
    time: float


class GapDetector:
    """Finds doors in the side walls from successive scans (see the module doc),
    with the side sonars of ``description`` (default: the LABMATE)."""

    def __init__(
        self, config: DoorFinderConfig | None = None, description: RobotDescription | None = None
    ) -> None:
        self.config = config or DoorFinderConfig()
        c = self.config
        robot = description or load_description("labmate")
        left = robot.sector(SensorKind.SONAR, Sector.LEFT)
        right = robot.sector(SensorKind.SONAR, Sector.RIGHT)
        for side, sonars in (("left", left), ("right", right)):
            if not sonars:
                raise DescriptionError(
                    f"the door finder reads the side sonars, and robot description "
                    f"{robot.name!r} has no sonar on its {side} side (sonars: "
                    f"{len(robot.sonars)})"
                )
        self._sides = ((1, left), (-1, right))
        self._perpendicular = {
            1: _perpendicular(robot, left, 1),
            -1: _perpendicular(robot, right, -1),
        }
        # Each sonar's place in polar form around the centre, and where it looks.
        self._places = [_polar(s.x, s.y, s.bearing) for s in robot.sonars]
        self._bearings = robot.sonar_bearings()
        cone = c.cone_half_width
        if cone is None:
            cone = max((robot.sonars[i].half_cone for i in (*left, *right)), default=15.0)
        self._cone = math.radians(cone)
        self._critical = math.radians(c.critical_angle)
        self._walls: dict[int, deque[float]] = {
            1: deque(maxlen=c.wall_samples),
            -1: deque(maxlen=c.wall_samples),
        }
        self._open: dict[int, dict[int, int]] = {1: {}, -1: {}}
        self.doors: deque[Door] = deque(maxlen=c.keep_doors)

    def wall(self, side: int) -> float | None:
        samples = self._walls[side]
        return statistics.median(samples) if len(samples) >= 3 else None

    def feed(self, scan: SonarScan, pose: Pose, time: float) -> list[Door]:
        """Use one scan taken at odometry ``pose``; returns the doors newly found."""
        if abs(math.degrees(pose.heading)) > self.config.max_heading:
            return []
        found: list[Door] = []
        for side, sonars in self._sides:
            self._wall_samples(side, scan, pose)
            wall = self.wall(side)
            if wall is None:
                continue
            cells: set[int] = set()
            for i in sonars:
                footprint = self._open_footprint(side, i, scan.ranges[i], pose, wall)
                if footprint is not None:
                    lo, hi = footprint
                    cells.update(range(math.ceil(lo / CELL), math.floor(hi / CELL) + 1))
            counts = self._open[side]
            for cell in cells:
                counts[cell] = counts.get(cell, 0) + 1
            found.extend(self._runs(side, pose.x, wall, time))
            self._forget(counts, pose.x)
        self.doors.extend(found)
        return found

    @property
    def cells(self) -> int:
        """How many cells hold open evidence (or a reported door's mark)."""
        return sum(len(counts) for counts in self._open.values())

    def _forget(self, counts: dict[int, int], x: float) -> None:
        """Drop the cells more than ``memory`` behind ``x``."""
        behind = math.floor((x - self.config.memory) / CELL)
        for cell in [cell for cell in counts if cell < behind]:  # a few dozen at most
            del counts[cell]

    def _ring(self, i: int, pose: Pose) -> tuple[float, float, float]:
        """Where sonar ``i`` is and where it looks, in the odometry frame."""
        radius, place = self._places[i]
        at = pose.heading + place
        return (
            pose.x + radius * math.cos(at),
            pose.y + radius * math.sin(at),
            pose.heading + self._bearings[i],
        )

    def _wall_samples(self, side: int, scan: SonarScan, pose: Pose) -> None:
        samples = self._walls[side]
        for i in self._perpendicular[side]:
            r = scan.ranges[i]
            if not math.isfinite(r):
                continue
            _, ring_y, _ = self._ring(i, pose)
            estimate = ring_y + side * r
            current = self.wall(side)
            if current is None or abs(estimate - current) < self.config.depth:
                samples.append(estimate)

    def _open_footprint(
        self, side: int, i: int, r: float, pose: Pose, wall: float
    ) -> tuple[float, float] | None:
        """The x interval of the wall line that sonar ``i`` saw open, if it did."""
        ring_x, ring_y, angle = self._ring(i, pose)
        perp = side * (wall - ring_y)
        if perp <= 0:
            return None
        # incidence of the cone's axis on the wall
        centre = math.remainder(angle - side * math.pi / 2, math.tau)
        lo = max(centre - self._cone, -self._critical)
        hi = min(centre + self._cone, self._critical)
        if lo >= hi:
            return None  # this sonar cannot echo from that wall at all
        nearest = 0.0 if lo <= 0 <= hi else min(abs(lo), abs(hi))
        if r <= perp / math.cos(nearest) + self.config.depth:
            return None
        x1, x2 = ring_x - side * perp * math.tan(lo), ring_x - side * perp * math.tan(hi)
        return (x1, x2) if x1 <= x2 else (x2, x1)

    def _runs(self, side: int, x: float, wall: float, time: float) -> list[Door]:
        c = self.config
        counts = self._open[side]
        confirmed = sorted(cell for cell, n in counts.items() if n >= c.confirmations)
        found: list[Door] = []
        start = prev = None
        for cell in [*confirmed, None]:
            if cell is not None and prev is not None and cell == prev + 1:
                prev = cell
                continue
            if start is not None and prev is not None:
                lo, hi = start * CELL, (prev + 1) * CELL
                width, middle = hi - lo, (lo + hi) / 2
                if c.min_width <= width <= c.max_width and x >= middle + c.settle:
                    door = Door("left" if side == 1 else "right", middle, width, wall, time)
                    found.append(door)
                    for k in range(start - 4, prev + 5):
                        counts.pop(k, None)  # reported: do not find it again
                    counts.update(dict.fromkeys(range(start - 4, prev + 5), -(10**9)))
            start = prev = cell
        return found


class DoorPhase(StrEnum):
    """Where the door finder is on its way through a door (see
    :data:`TRANSITIONS`)."""

    SEARCH = "search"
    ALIGN = "align"
    STOP = "stop"
    TURN = "turn"
    THROUGH = "through"
    DONE = "done"


TRANSITIONS: dict[DoorPhase, tuple[DoorPhase, str]] = {
    DoorPhase.SEARCH: (DoorPhase.ALIGN, "a door is confirmed (and ``steer``)"),
    DoorPhase.ALIGN: (DoorPhase.STOP, "abeam of the door's centre"),
    DoorPhase.STOP: (DoorPhase.TURN, "the robot is stopped"),
    DoorPhase.TURN: (DoorPhase.THROUGH, "facing the door, within ``turn_tolerance``"),
    DoorPhase.THROUGH: (DoorPhase.DONE, "``through_distance`` travelled"),
}
"""Every transition, one per phase: the next phase and what ends this one.  A
phase that ends hands the same frame to the next; DONE is the end (succeeded)."""

_Step = tuple[bool, Command | None]
"""What a phase makes of a frame: whether it has ended, and its command."""


class DoorFinder(Behaviour):
    """``react(frame)``: finds doors (``doors``) and, if ``steer``, goes through
    the first one it finds.  Its ``status`` is succeeded once through it.
    ``description``: the robot whose side sonars it reads (default: the LABMATE)."""

    def __init__(
        self,
        config: DoorFinderConfig | None = None,
        name: str = NAME,
        priority: int = PRIORITY,
        description: RobotDescription | None = None,
    ) -> None:
        self.config = config or DoorFinderConfig()
        self.detector = GapDetector(self.config, description)
        self.name = name
        self.priority = priority
        self.phase = DoorPhase.SEARCH
        self.target: Door | None = None
        self._rotated_at = -1.0
        self._through_from: Pose | None = None
        self._steps: dict[DoorPhase, Callable[[Frame, RobotState], _Step]] = {
            DoorPhase.SEARCH: self._search,
            DoorPhase.ALIGN: self._align,
            DoorPhase.STOP: self._stop,
            DoorPhase.TURN: self._turn,
            DoorPhase.THROUGH: self._through,
        }

    @property
    def doors(self) -> list[Door]:
        """The doors found so far (the last ``keep_doors``)."""
        return list(self.detector.doors)

    def on_detach(self) -> None:
        """Called when detached: a passage under way is given up (attached again,
        it searches for the next door)."""
        if self.phase is not DoorPhase.DONE:
            self.phase, self.target = DoorPhase.SEARCH, None

    def react(self, frame: Frame) -> Command | None:
        state = frame.state
        if state is None:
            return None
        if state.motion is Motion.ROTATING:
            self._rotated_at = frame.time
        while self.phase is not DoorPhase.DONE:
            ended, command = self._steps[self.phase](frame, state)
            if not ended:
                return command
            self.phase = TRANSITIONS[self.phase][0]
            if self.phase is DoorPhase.THROUGH:
                self._through_from = state.pose
            elif self.phase is DoorPhase.DONE:
                self.status = Status.SUCCEEDED
        return None

    # -- the phases, one step each (see TRANSITIONS) ------------------------------

    def _search(self, frame: Frame, state: RobotState) -> _Step:
        scan = frame.sonar
        if scan is None or state.motion is Motion.ROTATING or scan.times[0] <= self._rotated_at:
            return False, None
        found = self.detector.feed(scan, scan.pose, frame.time)
        if found and self.config.steer:
            self.target = found[0]
            return True, None
        return False, None

    def _align(self, frame: Frame, state: RobotState) -> _Step:
        c, door = self.config, self.target
        assert door is not None
        error = state.pose.x - door.centre
        if abs(error) <= c.align_tolerance:
            return True, None
        speed = c.align_speed
        return False, Command.go_backward(speed) if error > 0 else Command.go_forward(speed)

    def _stop(self, frame: Frame, state: RobotState) -> _Step:
        if state.motion is Motion.STOPPED:
            return True, None
        return False, Command.stop()

    def _turn(self, frame: Frame, state: RobotState) -> _Step:
        c, door, pose = self.config, self.target, state.pose
        assert door is not None
        if state.motion is Motion.ROTATING:
            return False, None
        goal = math.pi / 2 if door.side == "left" else -math.pi / 2
        error = math.degrees(math.remainder(goal - pose.heading, math.tau))
        if abs(error) <= c.turn_tolerance:
            return True, None
        angle = min(abs(error), c.max_turn)  # in steps: the server's deadman
        return False, Command.turn_left(angle) if error > 0 else Command.turn_right(angle)

    def _through(self, frame: Frame, state: RobotState) -> _Step:
        start, pose = self._through_from, state.pose
        assert start is not None
        if math.hypot(pose.x - start.x, pose.y - start.y) >= self.config.through_distance:
            return True, None
        return False, Command.go_forward(self.config.through_speed)
