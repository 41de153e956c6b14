"""The simulated robot: a :class:`~commanding_sensors.robot.Robot` over a
:class:`~.world.World`, built from a
:class:`~commanding_sensors.description.RobotDescription` (the LABMATE's unless
told otherwise): its body, drive, sonars, infrared sensors and bumpers.

**Stepping.**  The physics runs at a fixed step ``dt`` (100 Hz by default) in the
event loop's time.  There is no background task: every call and every public
reading (``true_pose``, ``odometry``, ``motion``, ``time``) first catches the
simulation up to ``loop.time()``, step by step, so contact with a wall happens at
the right simulated time whether or not anyone is reading sensors.  A long
catch-up does not take every step: a robot at rest jumps to now at once, and one
in steady motion (speeds reached, no turn under way) jumps along its arc in closed
form as far as no wall is within reach of its body; only the last steps before
now, which the sonar ring looks back on, are taken one by one.  ``async with
SimulatedRobot(...) as robot:`` is supported and stops the robot on exit.

**Time mode.**  ``realtime=False`` (fast) needs the virtual clock of
:mod:`commanding_sensors.clock`; ``realtime=True`` needs an ordinary loop.  The
first call on the wrong kind of loop raises ``RuntimeError`` saying which to use:
run the program with ``clock.run(main(), realtime=...)`` with the same value.

**Commands.**

- ``GO-FRWD`` / ``GO-BKWD``: drive straight at ``speed`` (clamped to
  ``max_linear``) until superseded; ``VELOCITY`` sets both speeds (clamped).
  Speeds change at most at the configured accelerations.
- ``TURN-LEFT`` / ``TURN-RIGHT``: brake the translation, rotate in place by
  ``angle`` (as the odometry measures it, at ``turn_rate``), then **resume the
  previous translation** (the linear speed of the last ``GO-*`` or ``VELOCITY``;
  its angular part is not resumed).  So a robot driving forward that turns keeps
  going forward after the turn, which is what the paper's reaction control
  assumes.  A turn during a turn replaces the remaining angle and keeps the
  translation to resume.  ``execute`` returns at once; the motion state is
  ``rotating`` until the turn is done.
- ``STOP`` (and :meth:`stop`): brake to zero at the maximum deceleration (the
  drive's ``max_linear_decel``, which also slows any motion down), forget
  any turn and any translation to resume.
- ``RESET``: zero the odometry; the motion goes on.

**Cliffs.**  A description with cliff sensors (the Create 2's) gets
:meth:`read_cliffs`: which of them see a drop-off of the world.  The simulated
robot drives over a drop-off all the same (it only reports it); what stops a real
Create 2 at one in Safe mode is its OI (the emulator models that).

**Contact.**  A step that would make the body's outline cross a wall is not
taken: the body stops dead (speeds and commands zeroed, motion ``stopped``),
the bumpers touching the wall are pressed (and, while blocked, always the bumper
nearest the contact, even where the body has no bumper there: the simulator's
robot always feels a contact), and a :class:`CollisionRecord` is kept (once per
contact, not once per blocked step).

A full contact check also measures the body's clearance (how far its outline is
from the nearest wall, up to a metre); each step then subtracts how far any point
of the body can have moved (the centre's travel plus the turn times the
half-diagonal).  While what is left, the *slack*, exceeds the bumpers' margin, no
edge can cross a wall and no bumper probe can reach one, so the contact and
bumper casts are skipped: in a hallway most steps and bumper reads cast nothing.
"""

from __future__ import annotations

import asyncio
import bisect
import math
from collections import deque
from types import TracebackType
from typing import Annotated, Self

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ..clock import is_virtual
from ..commands import Command, CommandName
from ..description import RobotDescription, load_description
from ..robot import (
    BumperState,
    CliffState,
    InfraredScan,
    Motion,
    Pose,
    RobotError,
    RobotLimits,
    RobotState,
    SonarScan,
)
from .geometry import (
    FloatArray,
    IntArray,
    closest_points,
    point_segment_distance,
    segment_distance,
)
from .kinematics import DriveConfig, approach, arc, wrap
from .sensors import BumperConfig, InfraredConfig, Sensors, SonarConfig, cliffs_seen
from .telemetry import (
    CollisionRecord,
    CommandRecord,
    PlacedRecord,
    PoseRecord,
    Record,
    Telemetry,
)
from .world import World

_STILL = 1e-6  # m/s or rad/s: slower than this is standing still
_JUMP_MIN = 8  # steps: a catch-up jumps (see _jump) only further than this
_JUMP_RETRY = 64  # steps taken one by one before a catch-up tries to jump again
_CLEARANCE = 0.01  # m: a jump keeps the body at least this far from every wall
_SLACK_FLOOR = 1e-9  # m: slack at or under this (float noise) casts again


_NO_WALLS = np.zeros(0, dtype=np.intp)


class SimConfig(BaseModel):
    """Everything about one simulated robot that is not the world."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    drive: DriveConfig | None = None
    """the drive's limits and odometry errors; ``None``: the description's"""
    sonar: SonarConfig = SonarConfig()
    infrared: InfraredConfig = InfraredConfig()
    bumpers: BumperConfig = BumperConfig()
    dt: Annotated[float, Field(gt=0, le=0.1)] = 0.01
    """s, the physics step"""
    telemetry_period: Annotated[float, Field(gt=0)] = 0.1
    """s between two pose records"""
    skip_clear_casts: bool = True
    """Skip the contact and bumper casts while the body is provably clear of every
    wall (see *Contact* in the module's docstring); ``False`` casts on every step
    and every bumper read, with the same results, more slowly."""


class SimulatedRobot:
    """A simulated robot in ``world``; implements :class:`~commanding_sensors.Robot`.

    ``description`` is the robot (default: the LABMATE); ``config`` says how to
    simulate it (and may override the description's drive and sensor models).
    ``seed`` seeds the one random generator behind all sensor noise: the same seed,
    world, config and client program give the same run, record for record.
    ``telemetry`` is where it records (default: a :class:`Telemetry` that keeps
    everything; pass ``Telemetry(limit=N)`` for a long-lived robot).
    """

    def __init__(
        self,
        world: World,
        seed: int = 1,
        realtime: bool = False,
        config: SimConfig | None = None,
        telemetry: Telemetry | None = None,
        description: RobotDescription | None = None,
    ) -> None:
        self.world = world
        self.seed = seed
        self.realtime = realtime
        self.description = description or load_description("labmate")
        given = config or SimConfig()
        drive = given.drive or DriveConfig.from_description(self.description)
        self.config = given.model_copy(update={"drive": drive})
        """the config in use: ``config.drive`` is always set"""
        self.drive = drive
        if drive.max_linear * self.config.dt >= self.config.bumpers.margin:
            raise ValueError(
                "bumpers.margin must exceed one step's travel (drive.max_linear * dt = "
                f"{drive.max_linear * self.config.dt:g} m)"
            )
        self._outline = np.array(self.description.outline(), dtype=np.float64)
        world.check_pose(world.start, self._outline, what="start")
        limits = self.description.robot_limits()
        self.limits: RobotLimits = limits.model_copy(
            update={"max_speed": drive.max_linear, "max_angular": drive.max_angular}
        )
        """what the server lets through at submit: the description's limits, with
        the speeds of the drive simulated"""
        self.sensors = Sensors(
            world.grid,
            self.description,
            drive,
            self.config.sonar,
            self.config.infrared,
            self.config.bumpers,
        )
        self.telemetry = telemetry if telemetry is not None else Telemetry()
        self._rng = np.random.default_rng(seed)
        self._true = world.start
        self._odo = Pose(0.0, 0.0, 0.0)
        self._v = self._w = 0.0  # current speeds, as the controller believes them
        self._v_cmd = self._w_cmd = 0.0  # what it is driving towards
        self._turn_dir = 0.0  # +1 left, -1 right, 0 no turn in progress
        self._turn_left = 0.0  # rad still to turn
        self._resume = 0.0  # linear speed to resume after the turn
        self._blocked = False
        self._slack = -math.inf  # m: see *Contact* in the module's docstring
        self._skip_casts = self.config.skip_clear_casts
        self._contact_bumper: int | None = None
        self._epoch: float | None = None
        self._steps = 0
        self._dt = self.config.dt
        self._sample_every = max(1, round(self.config.telemetry_period / self.config.dt))
        # per step: the speed changes allowed, and (for the last speeds stepped at)
        # the true speeds and how far a point of the body can move
        self._dv = drive.max_linear_accel * self.config.dt
        decel = drive.max_linear_decel
        self._dv_brake = self._dv if decel is None else decel * self.config.dt
        self._dw = drive.max_angular_accel * self.config.dt
        self._speeds = (0.0, 0.0)
        self._true_speeds = drive.true_velocities(0.0, 0.0)
        self._reach = 0.0
        ring_steps = math.ceil(self.sensors.ring_period / self.config.dt)
        self._tail = ring_steps + 4  # steps a catch-up takes one by one (see _history)
        self._history: deque[tuple[float, Pose]] = deque(maxlen=self._tail)
        self._ring = asyncio.Lock()
        self._infrared_cast: tuple[Pose | None, FloatArray] = (None, np.zeros(0))
        self._loop: asyncio.AbstractEventLoop | None = None

    # -- the truth (for tests, figures, demos) -------------------------------------

    @property
    def true_pose(self) -> Pose:
        """Where the robot really is (clients never see this)."""
        self._catch_up_if_running()
        return self._true

    @property
    def odometry(self) -> Pose:
        """Where the robot believes it is, since the last ``RESET``."""
        self._catch_up_if_running()
        return self._odo

    @property
    def motion(self) -> Motion:
        """What the robot is doing: the commanded motion, or, once zero speed is
        commanded, the actual one (a braking robot is not stopped yet)."""
        self._catch_up_if_running()
        return self._motion()

    def _motion(self) -> Motion:
        if self._turn_dir:
            return Motion.ROTATING
        if self._v_cmd > 0:
            return Motion.FORWARD
        if self._v_cmd < 0:
            return Motion.BACKWARD
        if self._w_cmd:
            return Motion.ROTATING
        if abs(self._v) > _STILL:
            return Motion.FORWARD if self._v > 0 else Motion.BACKWARD
        return Motion.ROTATING if abs(self._w) > _STILL else Motion.STOPPED

    @property
    def time(self) -> float:
        """The simulation's own time: the end of its last physics step (after
        catching up: the last step at or before now)."""
        self._catch_up_if_running()
        return self._time()

    def _time(self) -> float:
        return (self._epoch or 0.0) + self._steps * self.config.dt

    def place(self, x: float, y: float, heading: float) -> None:
        """Put the robot at ``(x, y, heading)`` (radians), at rest.  The odometry is
        untouched.  Raises :class:`WorldError` if the body would overlap a wall."""
        self._catch_up_if_running()
        pose = Pose(float(x), float(y), float(heading))
        self.world.check_pose(pose, self._outline)
        self._true = pose
        self._slack = -math.inf
        self._halt()
        self._blocked = False
        self._history.append((self._time(), pose))
        self._record(PlacedRecord(time=self._time(), true_pose=pose))

    # -- Robot ------------------------------------------------------------------------

    async def __aenter__(self) -> Self:
        self._catch_up()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.stop()

    async def execute(self, command: Command) -> None:
        if not isinstance(command, Command):
            raise RobotError(f"not a Command: {command!r}")
        self._catch_up()
        self._record(CommandRecord(time=self._time(), command=command))
        drive = self.drive
        name = command.name
        if name is CommandName.RESET:
            self._odo = Pose(0.0, 0.0, 0.0)
        elif name is CommandName.STOP:
            self._halt(keep_speed=True)
        elif name in (CommandName.GO_FRWD, CommandName.GO_BKWD):
            assert command.speed is not None
            speed = min(command.speed, drive.max_linear)
            self._drive(speed if name is CommandName.GO_FRWD else -speed, 0.0)
        elif name is CommandName.VELOCITY:
            assert command.linear is not None and command.angular is not None
            self._drive(
                max(-drive.max_linear, min(drive.max_linear, command.linear)),
                max(-drive.max_angular, min(drive.max_angular, command.angular)),
            )
        else:  # TURN-LEFT, TURN-RIGHT
            assert command.angle is not None
            if not self._turn_dir:
                self._resume = self._v_cmd
            self._turn_dir = 1.0 if name is CommandName.TURN_LEFT else -1.0
            self._turn_left = math.radians(command.angle)
            self._v_cmd = self._w_cmd = 0.0

    async def stop(self) -> None:
        self._catch_up()
        self._record(CommandRecord(time=self._time(), command=Command.stop(), via="stop"))
        self._halt(keep_speed=True)

    async def read_state(self) -> RobotState:
        now = self._catch_up()
        state = RobotState(
            time=now, pose=self._odo, linear=self._v, angular=self._w, motion=self._motion()
        )
        self._record(state)
        return state

    async def read_sonars(self) -> SonarScan:
        """Fire the ring: each sonar fires when the description's firing schedule
        says, after the call, and the scan returns when the ring is done.  One ring
        at a time."""
        offsets, period = self.sensors.fire_offsets, self.sensors.ring_period
        async with self._ring:
            start = self._catch_up()
            times = [start + offset for offset in offsets]
            await asyncio.sleep(period)
            end = self._catch_up()
            poses = self._poses_at(times)
            # The infrared in the same cast, for a read_infrared at this pose (the
            # sensing cycle's next reads); its noise is drawn when it is read.
            pose = self._true
            ranges, infrared = self.sensors.ring_and_infrared(poses, pose, self._rng)
            self._infrared_cast = (pose, infrared)
            scan = SonarScan(
                time=end, ranges=tuple(ranges.tolist()), times=tuple(times), pose=self._odo
            )
        self._record(scan)
        return scan

    async def read_infrared(self) -> InfraredScan:
        now = self._catch_up()
        pose, distances = self._infrared_cast
        if pose is not self._true:  # moved (or placed) since the ring's cast
            distances = self.sensors.infrared_distances(*self._true)
        self._infrared_cast = (None, distances)
        ranges = self.sensors.infrared_reading(distances, self._rng)
        scan = InfraredScan(time=now, ranges=tuple(ranges.tolist()))
        self._record(scan)
        return scan

    async def read_bumpers(self) -> BumperState:
        now = self._catch_up()
        state = BumperState(time=now, pressed=self._pressed())
        self._record(state)
        return state

    @property
    def cliff_count(self) -> int:
        """How many cliff sensors the description has (0 on the LABMATE: the
        sensing task then never calls :meth:`read_cliffs`)."""
        return len(self.description.cliffs)

    async def read_cliffs(self) -> CliffState:
        """Which cliff sensors see a drop-off of the world (its ``cliffs`` areas) at
        the true pose (noise-free: a drop-off is there or not).  Not kept in the
        telemetry."""
        now = self._catch_up()
        return CliffState(time=now, seen=cliffs_seen(self.world, self.description, self._true))

    def _pressed(self) -> tuple[bool, ...]:
        """The bumpers: those whose probes sense a wall, and while the body is
        blocked against a wall, always the one at the contact (a wall's end can
        touch a bumper between its probes)."""
        if self._slack > _SLACK_FLOOR:
            return self.sensors.none_pressed  # the body is clear: no probe can reach a wall
        pressed = self.sensors.bumpers(*self._true).tolist()
        if self._blocked and self._contact_bumper is not None:
            pressed[self._contact_bumper] = True
        return tuple(pressed)

    # -- the simulation ----------------------------------------------------------------

    def _record(self, record: Record) -> None:
        self.telemetry.append(record)

    def _drive(self, linear: float, angular: float) -> None:
        self._turn_dir = 0.0
        self._v_cmd, self._w_cmd = linear, angular

    def _halt(self, keep_speed: bool = False) -> None:
        """Command zero speed; without ``keep_speed`` also stop dead (no braking)."""
        self._turn_dir = 0.0
        self._resume = self._v_cmd = self._w_cmd = 0.0
        if not keep_speed:
            self._v = self._w = 0.0

    def _check_loop(self) -> asyncio.AbstractEventLoop:
        loop = asyncio.get_running_loop()
        if loop is not self._loop:
            if is_virtual(loop) == self.realtime:
                wanted = "real-time" if self.realtime else "virtual-time (fast)"
                raise RuntimeError(
                    f"SimulatedRobot(realtime={self.realtime}) needs a {wanted} event loop; "
                    f"run the program with commanding_sensors.clock.run(main(), "
                    f"realtime={self.realtime})"
                )
            self._loop = loop
        return loop

    def _catch_up_if_running(self) -> None:
        try:
            asyncio.get_running_loop()
        except RuntimeError:
            return
        self._catch_up()

    def _catch_up(self) -> float:
        """Step the physics up to the loop's time; returns that time."""
        now = self._check_loop().time()
        if self._epoch is None:
            self._epoch = now
            self._history.append((now, self._true))
            self._sample()
        due = math.floor((now - self._epoch) / self.config.dt + 1e-9)
        while self._steps < due:
            # The last steps are taken one by one: the sonar ring looks back on them.
            if due - self._steps > _JUMP_MIN + self._tail and self._jump(due - self._tail):
                continue
            for _ in range(min(_JUMP_RETRY, due - self._steps)):
                self._step()
        return now

    def _jump(self, due: int) -> bool:
        """Move the robot from its step to step ``due`` (or part of the way) in one
        go, if the motion there needs no stepping: at rest, or in steady motion (the
        speeds reached, no turn under way) with no wall within reach of the body
        along the arc.  Returns whether it moved; the result is the one the steps
        would give, up to rounding."""
        if self._turn_dir or self._v != self._v_cmd or self._w != self._w_cmd:
            return False
        n = due - self._steps
        if self._v or self._w:
            n = self._clear_steps(n)
            if n < _JUMP_MIN:
                return False
        first = self._steps
        start_true, start_odo = self._true, self._odo
        vt, wt = self.drive.true_velocities(self._v, self._w)
        dt = self.config.dt

        def at(k: int) -> tuple[Pose, Pose]:
            """The true pose and the odometry ``k`` steps after ``first``."""
            if not (self._v or self._w):
                return start_true, start_odo
            true, odo = arc(start_true, vt, wt, k * dt), arc(start_odo, self._v, self._w, k * dt)
            return Pose(true.x, true.y, wrap(true.heading)), Pose(odo.x, odo.y, wrap(odo.heading))

        # The pose records the steps would have made (only those a bounded
        # telemetry would keep: the others count as dropped at once).
        every = self._sample_every
        samples = range((first // every + 1) * every, first + n + 1, every)
        limit = self.telemetry.limit
        if limit is not None and len(samples) > limit:
            self.telemetry.skip(len(samples) - limit)
            samples = samples[len(samples) - limit :]
        for k in samples:
            self._steps = k
            self._true, self._odo = at(k - first)
            self._sample()
        self._steps = first + n
        self._true, self._odo = at(n)
        self._slack = -math.inf
        if self._v or self._w:
            self._blocked = False
        self._history.append((self._time(), self._true))
        return True

    def _clear_steps(self, n: int) -> int:
        """At most ``n``: how many steps of the current steady motion keep the body
        clear of every wall (halving ``n`` until they do; 0 if none found)."""
        drive, dt = self.drive, self.config.dt
        vt, wt = drive.true_velocities(self._v, self._w)
        reach = self.sensors.radius + _CLEARANCE
        seg = self.world.segments
        x, y, heading = self._true
        if abs(wt) > 1e-12:
            # Whole turns: the body stays in the annulus its circle sweeps.
            r = vt / wt
            cx, cy = x - r * math.sin(heading), y + r * math.cos(heading)
            centre = np.array([cx, cy])
            nearest = point_segment_distance(centre, seg.a, seg.b)
            farthest = np.maximum(np.hypot(*(seg.a - centre).T), np.hypot(*(seg.b - centre).T))
            if not np.any((nearest <= abs(r) + reach) & (farthest >= abs(r) - reach)):
                return n
            n = min(n, math.floor(math.pi / 2 / (abs(wt) * dt)))  # a quarter turn at most
        p = np.array([x, y])
        while n >= _JUMP_MIN:
            # Within the body's reach of the chord, widened by the arc's sagitta.
            end = arc(self._true, vt, wt, n * dt)
            sagitta = abs(vt / wt) * (1 - math.cos(wt * n * dt / 2)) if abs(wt) > 1e-12 else 0.0
            q = np.array([end.x, end.y])
            if not np.any(segment_distance(p, q, seg.a, seg.b) <= reach + sagitta):
                return n
            n //= 2
        return 0

    def _sample(self) -> None:
        self._record(
            PoseRecord(
                time=self._time(),
                true_pose=self._true,
                odometry=self._odo,
                linear=self._v,
                angular=self._w,
                motion=self._motion(),
            )
        )

    def step(self) -> None:
        """One physics step, outside the event loop's clock (benchmarks, tests)."""
        self._step()

    def _step(self) -> None:
        drive, dt = self.drive, self._dt
        if self._turn_dir:
            w_goal = self._turn_dir * min(
                drive.turn_rate, math.sqrt(2 * drive.max_angular_accel * self._turn_left)
            )
            v_goal = 0.0
        else:
            v_goal, w_goal = self._v_cmd, self._w_cmd
        # (speeds already reached, the usual case, are kept without the arithmetic)
        if self._v == v_goal:
            v = v_goal
        else:
            slowing = v_goal < self._v if self._v > 0 else v_goal > self._v
            v = approach(self._v, v_goal, self._dv_brake if slowing else self._dv)
        w = w_goal if self._w == w_goal else approach(self._w, w_goal, self._dw)
        if self._turn_dir and abs(w) * dt > self._turn_left:
            w = math.copysign(self._turn_left / dt, w)
        self._steps += 1
        if v or w:
            if (v, w) != self._speeds:
                self._speeds = v, w
                self._true_speeds = vt, wt = drive.true_velocities(v, w)
                self._reach = (abs(vt) + abs(wt) * self.sensors.radius) * dt
            vt, wt = self._true_speeds
            new = arc(self._true, vt, wt, dt)
            # (the slack test of _walls_touched first, inline: it usually skips)
            slack = self._slack - self._reach
            if slack > _SLACK_FLOOR:
                self._slack, walls = slack, _NO_WALLS
            else:
                walls = self._walls_touched(new, self._reach)
            if len(walls):
                self._contact(walls)
            else:
                self._true = Pose(new.x, new.y, wrap(new.heading))
                odo = arc(self._odo, v, w, dt)
                self._odo = Pose(odo.x, odo.y, wrap(odo.heading))
                self._v, self._w = v, w
                self._blocked = False
                if self._turn_dir and self._turn_dir * w > 0:
                    self._turn_left -= abs(w) * dt
                    if self._turn_left <= 1e-9:  # done: the wheels stop turning here
                        self._turn_dir = 0.0
                        self._w = 0.0
                        self._v_cmd, self._w_cmd = self._resume, 0.0
        else:
            self._v = self._w = 0.0
        self._history.append(((self._epoch or 0.0) + self._steps * dt, self._true))
        if self._steps % self._sample_every == 0:
            self._sample()

    def _walls_touched(self, new: Pose, moved: float) -> IntArray:
        """The contact test at ``new``, which no point of the body is farther than
        ``moved`` from where it was: skipped while the slack allows (see *Contact*
        in the module's docstring), else cast, measuring the clearance anew."""
        self._slack -= moved
        if self._slack > _SLACK_FLOOR:
            return _NO_WALLS
        walls = self.sensors.contact(*new)
        if self._skip_casts and not len(walls):
            self._slack = self.sensors.clearance(*new) - self.config.bumpers.margin
        return walls

    def _contact(self, walls: IntArray) -> None:
        self._slack = -math.inf
        self._halt()
        if not self._blocked:
            labels = self.world.segments.labels
            self._contact_bumper = self._bumper_towards(walls)
            self._blocked = True
            pressed = self._pressed()
            self._record(
                CollisionRecord(
                    time=self._time(),
                    true_pose=self._true,
                    odometry=self._odo,
                    walls=tuple(sorted({labels[i] for i in walls})),
                    pressed=pressed,
                )
            )
        self._blocked = True

    def _bumper_towards(self, walls: IntArray) -> int | None:
        """The bumper facing the nearest point of the walls touched: the one whose
        probes are nearest to where the body's edge faces that point (on the
        LABMATE: the half side the point lies beyond).  ``None``: no bumpers."""
        seg = self.world.segments
        x, y, heading = self._true
        centre = np.array([x, y])
        points = closest_points(centre, seg.a[walls], seg.b[walls])
        dx, dy = points[np.argmin(np.hypot(*(points - centre).T))] - centre
        c, s = math.cos(heading), math.sin(heading)
        u, v = c * dx + s * dy, -s * dx + c * dy  # robot frame: u ahead, v to the left
        return self.sensors.nearest_bumper(float(u), float(v))

    def _poses_at(self, times: list[float]) -> FloatArray:
        """The true pose at each time (the last step at or before it)."""
        stamps = [t for t, _ in self._history]
        poses = [p for _, p in self._history]
        out = [poses[max(0, bisect.bisect_right(stamps, t + 1e-9) - 1)] for t in times]
        return np.array(out, dtype=np.float64)
