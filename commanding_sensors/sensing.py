"""The one sensing task: it reads the robot's sensors and publishes each reading to
every subscriber.  No client polls the robot itself; a new sensor or client adds a
subscriber, not work in someone else's loop (the paper's point against a central
controller).

::

    async with Server(robot) as server, SensorHub(server) as hub:
        hub.attach(CollisionAvoidance())       # a reactor: react(frame) -> Command | None
        hub.attach(Navigator())
        await asyncio.sleep(60)

The sensing cycle
-----------------
Each cycle reads the sonar ring (as long as the robot's firing schedule takes:
0.3 s on the LABMATE, 0.32 s on the Pioneer 3-DX), then the state, the
infrared sensors, the bumpers and, on a robot that has them (the Create 2), the
cliff sensors (:func:`~commanding_sensors.robot.cliff_reader`), keeps the state as the server's
(:meth:`Server.note_state`) and publishes one :class:`Frame`.

How decisions are tied to the cycle (the hold protocol)
-------------------------------------------------------
Before it hands a frame to its subscribers the hub opens a server *hold*
(:meth:`Server.hold`): the arbiter does not decide while it is open.  A subscriber
has *reacted* to a frame when it asks for the next one (``async for`` comes back
round), calls :meth:`Readings.reacted`, or closes; it submits with
``client.submit_nowait`` before that.  When every subscriber has reacted the hold
is released, so all the commands reacting to one reading are decided in one
decision, whichever order the tasks ran in.  A subscriber that is too slow only
costs the server's ``hold_timeout``; the next frame releases a hold still open.
A subscriber that falls behind gets the newest frame (the skipped ones are counted
in :attr:`Readings.skipped`): stale readings are worth nothing.

Bumpers and the release policy
------------------------------
A separate watch reads the bumpers every ``bumper_period`` (and each cycle reads
them too).  On a new contact it triggers the ``"bumpers"`` emergency exit: the
robot stops at once and every motion command is refused.  Recovery:

1. once the exit has been triggered ``release_after`` seconds and the robot is
   stopped, the exit is released and a **lock at priority 1** is engaged instead
   (owner ``"bumpers"``): only collision avoidance (priority 1) may move the robot,
   and it backs away from the contact (see
   :mod:`commanding_sensors.clients.collision_avoidance`);
2. while locked, the bumpers pressed at release are the known contact; a bumper
   that was not pressed then (a new contact) triggers the exit again;
3. the lock is released once no bumper has been pressed for ``clear_for``
   seconds; the other clients then get control back.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable
from typing import Annotated, TypeVar

from pydantic import BaseModel, ConfigDict, Field

from .frames import Frame, Reactor, Status, notify_attached, notify_detached, status_of
from .robot import BumperState, Motion, Robot, RobotState, cliff_reader
from .server import Client, Hold, Lock, Server

logger = logging.getLogger("commanding_sensors.sensing")

__all__ = ["Attached", "HubConfig", "Readings", "SensorHub"]

BUMPERS_EXIT = "bumpers"
T = TypeVar("T")


class HubConfig(BaseModel):
    """The sensing task's settings and the bumper release policy."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    period: Annotated[float, Field(gt=0)] = 0.05
    """s, the shortest sensing cycle (a robot that answers at once is not polled
    faster than this)"""
    bumper_period: Annotated[float, Field(gt=0)] | None = 0.02
    """s between two bumper reads of the watch; ``None``: bumpers once per cycle"""
    release_after: Annotated[float, Field(ge=0)] = 0.5
    """s the bumpers exit stays triggered before recovery may start"""
    clear_for: Annotated[float, Field(ge=0)] = 1.0
    """s with no bumper pressed before the recovery lock is released"""
    recovery_priority: Annotated[int, Field(ge=1, le=10)] = 1
    """the lock engaged during recovery: commands of lower priority are refused"""
    read_timeout: Annotated[float, Field(gt=0)] = 3.0
    """s: a sensor read that takes longer fails (the frame says so), so a robot
    that stops answering cannot stall sensing unnoticed"""


class Readings:
    """A subscription to the hub's frames: ``async for frame in readings``.

    Asking for the next frame means *reacted to the last one* (see the module's
    docstring); :meth:`reacted` says so explicitly, e.g. before awaiting a verdict.
    """

    def __init__(self, hub: SensorHub, name: str) -> None:
        self._hub = hub
        self.name = name
        self._frame: Frame | None = None
        self._new = asyncio.Event()
        self._owed = 0  # seq of the frame returned to the subscriber, not yet reacted to
        self.skipped = 0
        self.closed = False

    def _deliver(self, frame: Frame) -> None:
        if self._frame is not None and self._new.is_set():
            self.skipped += 1
        self._frame = frame
        self._new.set()

    def reacted(self) -> None:
        """This subscriber is done with the frame it was given last (a frame
        delivered but not yet returned to it does not count)."""
        if self._owed:
            seq, self._owed = self._owed, 0
            self._hub._reacted(seq)

    def close(self) -> None:
        if not self.closed:
            self.reacted()
            if self._frame is not None and self._new.is_set():
                self._hub._reacted(self._frame.seq)  # it will never react to this one
            self.closed = True
            self._hub._subscribers.pop(self, None)
            self._new.set()

    def __aiter__(self) -> Readings:
        return self

    async def __anext__(self) -> Frame:
        self.reacted()
        while True:
            if self.closed:
                raise StopAsyncIteration
            if self._new.is_set() and self._frame is not None:
                self._new.clear()
                self._owed = self._frame.seq
                return self._frame
            await self._new.wait()


class Attached:
    """A reactor running as a client (from :meth:`SensorHub.attach`)."""

    def __init__(
        self, hub: SensorHub, reactor: Reactor, client: Client, readings: Readings
    ) -> None:
        self._hub = hub
        self.reactor = reactor
        self.client = client
        self.readings = readings
        self.detached = False

    @property
    def status(self) -> Status:
        """The reactor's :class:`~commanding_sensors.frames.Status` (running if it
        has none)."""
        return status_of(self.reactor)

    def detach(self) -> None:
        """Stop reacting and leave the server; the reactor's ``on_detach`` is
        called (once, however it ends)."""
        self.readings.close()
        self.client.disconnect()
        self._ended()

    def _ended(self) -> None:
        if self.detached:
            return
        self.detached = True
        self._hub._attached.pop(self, None)
        try:
            notify_detached(self.reactor)
        except Exception:
            logger.exception("%s: on_detach raised; it is detached all the same", self.reactor.name)

    def __repr__(self) -> str:
        return f"Attached({self.reactor.name!r}, client {self.client.id})"


class SensorHub:
    """The sensing task.  ``async with SensorHub(server) as hub:`` starts it (and
    the bumper watch); leaving ends both, releases what they hold and closes every
    subscription.  ``robot`` defaults to the server's."""

    def __init__(
        self, server: Server, robot: Robot | None = None, config: HubConfig | None = None
    ) -> None:
        self.server = server
        self.robot = robot if robot is not None else server.robot
        self.config = config or HubConfig()
        self._read_cliffs = cliff_reader(self.robot)  # None: no cliff sensors, never read
        # In the order they subscribed (a set's order would follow object identity,
        # which differs from process to process: same seed, same trace).
        self._subscribers: dict[Readings, None] = {}
        self._attached: dict[Attached, None] = {}  # attached and not yet ended, in order
        self._seq = 0
        self._owing = 0
        self._hold: Hold | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self.latest: Frame | None = None
        self.frames = 0
        self._on_frame: list[Callable[[Frame], None]] = []
        # bumper policy state
        self._exit = server.emergency_exit(BUMPERS_EXIT)
        self._recovery: Lock | None = None
        self._known: frozenset[int] = frozenset()
        self._triggered_at = 0.0
        self._clear_since: float | None = None
        self.contacts = 0
        self._failing: set[str] = set()  # readings failing now (logged once)

    # ------------------------------------------------------------------ lifecycle

    async def __aenter__(self) -> SensorHub:
        self._loop = asyncio.get_running_loop()
        self._tasks.append(asyncio.create_task(self._sense(), name="sensor-hub"))
        if self.config.bumper_period is not None:
            self._tasks.append(asyncio.create_task(self._watch(), name="bumper-watch"))
        return self

    async def __aexit__(self, *exc: object) -> None:
        for task in self._tasks:
            task.cancel()
        try:
            results = await asyncio.gather(*self._tasks, return_exceptions=True)
            for result in results:
                if isinstance(result, Exception):
                    logger.error("a sensing task had failed: %r", result)
        finally:
            self._tasks.clear()
            self._release_hold()
            for readings in list(self._subscribers):
                readings.close()
            for attached in list(self._attached):
                attached._ended()  # one whose task never ran has not been told yet
            if self._recovery is not None:
                self._recovery.release()
                self._recovery = None

    # ------------------------------------------------------------------ subscribers

    def subscribe(self, name: str = "") -> Readings:
        """A new subscription; it receives every frame published from now on."""
        readings = Readings(self, name)
        self._subscribers[readings] = None
        return readings

    def attach(
        self,
        reactor: Reactor,
        *,
        name: str | None = None,
        priority: int | None = None,
        hold: float | None = None,
        max_speed: float | None = None,
        max_turn_rate: float | None = None,
        clamp: bool = False,
    ) -> Attached:
        """Run ``reactor`` as a server client: on each frame, ``reactor.react(frame)``
        and submit the command it returns (if any).  It is subscribed at once, so it
        sees the very next frame.  ``hold``, ``max_speed``, ``max_turn_rate`` and
        ``clamp`` are its stream settings (:meth:`Server.connect
        <commanding_sensors.server.Server.connect>`).  Its lifecycle hooks (see
        :class:`~commanding_sensors.frames.Reactor`), if it has them: ``on_attach``
        now, before its client connects (an exception from it propagates and
        nothing is attached); ``on_detach`` once, when it stops reacting."""
        notify_attached(reactor)
        readings = self.subscribe(name or reactor.name)
        attached: Attached | None = None

        async def behaviour(client: Client) -> None:
            try:
                async for frame in readings:
                    if not client.connected:
                        break  # the server disconnected it: it has stopped reacting
                    command = reactor.react(frame)
                    if command is not None:
                        client.submit_nowait(command)
            finally:
                readings.close()
                if attached is not None:
                    attached._ended()

        try:
            client = self.server.run_client(
                name or reactor.name,
                behaviour,
                reactor.priority if priority is None else priority,
                hold=hold,
                max_speed=max_speed,
                max_turn_rate=max_turn_rate,
                clamp=clamp,
            )
        except BaseException:
            readings.close()
            notify_detached(reactor)
            raise
        attached = Attached(self, reactor, client, readings)
        self._attached[attached] = None
        return attached

    def on_frame(self, callback: Callable[[Frame], None]) -> None:
        """Call ``callback(frame)`` for each frame before subscribers get it (for
        recording a run; it must be quick and must not raise)."""
        self._on_frame.append(callback)

    def _reacted(self, seq: int) -> None:
        if seq == self._seq and self._owing > 0:
            self._owing -= 1
            if self._owing == 0:
                self._release_hold()

    def _release_hold(self) -> None:
        if self._hold is not None:
            self._hold.release()
            self._hold = None

    def _publish(self, frame: Frame) -> None:
        self._release_hold()  # a hold still open for the previous frame is stale
        self.latest = frame
        self.frames += 1
        for callback in self._on_frame:
            try:
                callback(frame)
            except Exception:
                logger.exception("an on_frame callback raised; the frame goes out anyway")
        subscribers = [r for r in self._subscribers if not r.closed]
        self._owing = len(subscribers)
        if subscribers:
            self._hold = self.server.hold()
        for readings in subscribers:
            readings._deliver(frame)

    # ------------------------------------------------------------------ the cycle

    async def _sense(self) -> None:
        """The sensing cycle, for as long as the hub runs: an error in one cycle (a
        callback that raises, an emergency stop that fails) is logged, and sensing
        goes on: a robot must never drive on with nobody reading its sensors."""
        period = self.config.period
        failing = False
        while True:
            start = self._loop.time()
            try:
                await self._cycle()
                failing = False
            except Exception:
                if not failing:  # once per run of failing cycles
                    logger.exception("a sensing cycle failed; sensing goes on")
                failing = True
            rest = period - (self._loop.time() - start)
            await asyncio.sleep(rest if rest > 0 else 0)

    async def _cycle(self) -> None:
        """One cycle: read every sensor, keep the state, act on the bumpers, publish."""
        robot, server, loop = self.robot, self.server, self._loop
        errors: dict[str, str] = {}
        sonar = await self._read("sonar", robot.read_sonars, errors)
        state = await self._read("state", robot.read_state, errors)
        infrared = await self._read("infrared", robot.read_infrared, errors)
        bumpers = await self._read("bumpers", robot.read_bumpers, errors)
        cliffs = None
        if self._read_cliffs is not None:
            cliffs = await self._read("cliffs", self._read_cliffs, errors)
        if state is not None:
            server.note_state(state)
        if bumpers is not None:
            await self._bumpers(bumpers, state)
        self._seq += 1
        self._publish(
            Frame(self._seq, loop.time(), sonar, infrared, bumpers, state, errors, cliffs)
        )

    async def _read(
        self, name: str, read: Callable[[], Awaitable[T]], errors: dict[str, str]
    ) -> T | None:
        """One sensor read; a failure (a RobotError, a dead link, no answer within
        ``read_timeout``) is noted in ``errors`` (logged once per run of failures)
        and the reading is ``None``."""
        try:
            async with asyncio.timeout(self.config.read_timeout):
                reading = await read()
        except Exception as error:  # TimeoutError included
            why = (
                f"no answer in {self.config.read_timeout:g} s"
                if isinstance(error, TimeoutError)
                else repr(error)
            )
            errors[name] = why
            if name not in self._failing:
                self._failing.add(name)
                logger.warning("reading the %s failed: %s", name, why)
            return None
        self._failing.discard(name)
        return reading

    async def _watch(self) -> None:
        assert self.config.bumper_period is not None
        while True:
            await asyncio.sleep(self.config.bumper_period)
            bumpers = await self._read("bumpers", self.robot.read_bumpers, {})
            if bumpers is not None:
                try:
                    await self._bumpers(bumpers, None)
                except Exception:
                    logger.exception("the bumper watch failed to act on a contact")

    async def _bumpers(self, bumpers: BumperState, state: RobotState | None) -> None:
        """The release policy (see the module's docstring)."""
        pressed = frozenset(i for i, p in enumerate(bumpers.pressed) if p)
        now = self._loop.time()
        exit = self._exit
        if pressed - self._known and not exit.triggered:
            self.contacts += 1
            self._known = pressed
            self._triggered_at = now
            self._clear_since = None
            if self._recovery is None:
                self._recovery = self.server.lock(self.config.recovery_priority, BUMPERS_EXIT)
            await exit.trigger(f"bumpers {sorted(pressed)} pressed")
            return
        if exit.triggered:
            if now - self._triggered_at < self.config.release_after:
                return
            if state is None:
                state = self.server.state
            if state is not None and state.motion is not Motion.STOPPED:
                return
            self._known = pressed
            exit.release()
            return
        if self._recovery is None:
            self._known = pressed
            return
        self._known = pressed  # a bumper that clears and touches again is a new contact
        if pressed:
            self._clear_since = None
        elif self._clear_since is None:
            self._clear_since = now
        elif now - self._clear_since >= self.config.clear_for:
            self._recovery.release()
            self._recovery = None
            self._known = frozenset()
