"""The simulated sensors: the sonar ring, the infrared proximity sensors, the
bumpers, and the body's contact test, all as rays cast by :func:`geometry.cast`,
for the robot a :class:`~commanding_sensors.description.RobotDescription` describes.

Sonar model: each sonar is a cone (the description's ``cone_deg``) sampled by
``rays_per_cone`` rays from the sonar's place on the body.  A ray echoes from the
first surface it meets unless the specular rule is on and it meets that surface at
more than ``critical_angle_deg`` from the surface normal (it is reflected away: no
echo).  The reading is the nearest echo of the cone, times ``1 + noise * N(0, 1)``;
a reading under ``min_range`` reads ``min_range`` (the transducer's blanking), one
over ``max_range`` reads ``inf``.

Infrared: narrow beams (``rays`` each, one by default) from where the description
puts them, short range, additive Gaussian noise.  Bumpers: the description's, each
pressed while a wall is within ``margin`` of one of its probes.

:class:`SonarConfig` and :class:`InfraredConfig` hold what only the simulator
needs (rays per cone, the specular rule) and, for every sensor of their kind at
once, overrides of the description's range, cone, noise and firing interval
(``None``: each sensor's own).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from ..body import to_world
from ..description import RobotDescription, Sensor
from .geometry import (
    POSE_FEATURES,
    Candidates,
    FloatArray,
    Rays,
    SegmentGrid,
    cast,
    cast_banded,
    cast_distance,
    outline_distance,
    pose_features,
    pose_features_of,
    pose_matrices,
    pose_matrices_of,
    pose_matrix,
    pose_take,
)
from .kinematics import DriveConfig

if TYPE_CHECKING:
    from .world import World

_CONFIG = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]


_RING_TRAVEL = 0.5
"""m: how far the body may move while the ring fires (the scan culls segments
around the pose of the first sonar; the last fires up to this far away)."""
_NEAR_BAND = 4.0
"""m: the sonar ring is cast first against segments this close, then only the rays
that found nothing against the rest (see :func:`geometry.cast_banded`)."""
_CLEAR_REACH = 1.0
"""m: how far :meth:`Sensors.clearance` looks for walls (farther ones read as this)."""


class SonarConfig(BaseModel):
    """How the sonars are simulated; the rest is the description's, unless given
    here for every sonar at once."""

    model_config = _CONFIG
    rays_per_cone: Annotated[int, Field(ge=1, le=64)] = 5
    specular: bool = True
    critical_angle_deg: Annotated[float, Field(gt=0, le=90)] = 40.0
    half_width_deg: Annotated[float, Field(ge=0, lt=90)] | None = None
    """half the cone; ``None``: half each sonar's ``cone_deg``"""
    min_range: NonNegative | None = None
    max_range: Positive | None = None
    noise: NonNegative | None = None
    """standard deviation relative to the reading; 0 turns noise off"""
    fire_interval: NonNegative | None = None
    """seconds between two firings; ``None``: the description's ``firing.interval``"""


class InfraredConfig(BaseModel):
    """How the infrared sensors are simulated; the rest is the description's, unless
    given here for every sensor at once."""

    model_config = _CONFIG
    rays: Annotated[int, Field(ge=1, le=16)] = 1
    half_width_deg: Annotated[float, Field(ge=0, lt=90)] | None = None
    min_range: NonNegative | None = None
    max_range: Positive | None = None
    noise: NonNegative | None = None
    """standard deviation in metres; 0 turns noise off"""


class BumperConfig(BaseModel):
    model_config = _CONFIG
    margin: Positive = 0.02
    """m: a bumper is pressed while a wall is this close to its part of the body.
    Must exceed one physics step's travel (``max_linear * dt``)."""


def _spread(half_width_deg: float, rays: int) -> FloatArray:
    if rays == 1:
        return np.zeros(1)
    h = math.radians(half_width_deg)
    return np.linspace(-h, h, rays)


def _spreads(halves: FloatArray, rays: int) -> FloatArray:
    """``(sensors, rays)``: each sensor's ray angles about its bearing."""
    if len(halves) == 0:
        return np.zeros((0, rays))
    return np.array([_spread(float(h), rays) for h in halves])


def _per_sensor(sensors: tuple[Sensor, ...], field: str, override: float | None) -> FloatArray:
    """One value per sensor: the override, or each sensor's own."""
    values = [override if override is not None else getattr(s, field) for s in sensors]
    return np.array(values, dtype=np.float64)


class Sensors:
    """Casts every sensor of one robot in one world.  Pure geometry and arithmetic:
    the caller passes the true poses and the random generator."""

    def __init__(
        self,
        grid: SegmentGrid,
        description: RobotDescription,
        drive: DriveConfig,
        sonar: SonarConfig,
        infrared: InfraredConfig,
        bumpers: BumperConfig,
    ) -> None:
        self.grid = grid
        self.description = description
        self.drive = drive
        self.sonar = sonar
        self.infrared = infrared
        self.bumper = bumpers
        # The body: its outline's edges, and how far it reaches from the centre.
        corners = np.array(description.outline(), dtype=np.float64)
        self._corners = corners
        self.radius = float(np.hypot(corners[:, 0], corners[:, 1]).max())
        """m: the farthest any point of the body is from the centre"""
        self._edges = _LocalRays.of(corners, np.roll(corners, -1, axis=0) - corners, 1.0)
        self._body_reach = self.radius + 0.1
        # Sonar rays in the robot frame: origins where the sonars sit, angles per
        # cone.  Laid out sonar major: ray ``j`` of sonar ``k`` is ray ``k * rays
        # per cone + j``, so that each sonar's rays are placed at the pose it fired
        # from.
        sonars = description.sonars
        self.sonar_count = len(sonars)
        interval = description.firing.interval
        offsets = description.sonar_fire_offsets()
        if sonar.fire_interval is not None and interval > 0:
            offsets = tuple(o / interval * sonar.fire_interval for o in offsets)
        self.fire_offsets = offsets
        """s after the ring starts that each sonar fires"""
        slots = len(description.firing.groups) or self.sonar_count
        self.ring_period = slots * (
            sonar.fire_interval if sonar.fire_interval is not None else interval
        )
        """s one firing of the ring takes"""
        bearings = np.array([s.bearing for s in sonars], dtype=np.float64)
        halves = _per_sensor(sonars, "half_cone", sonar.half_width_deg)
        spread = _spreads(halves, sonar.rays_per_cone)
        self._sonar_n = spread.shape[1]
        self._sonar_starts = np.arange(self.sonar_count) * self._sonar_n  # each cone's first ray
        self._sonar_min = _per_sensor(sonars, "min_range", sonar.min_range)
        self._sonar_max = _per_sensor(sonars, "max_range", sonar.max_range)
        self._sonar_noise = _per_sensor(sonars, "noise", sonar.noise)
        self._sonar_noisy = bool(np.any(self._sonar_noise > 0))
        origins = np.array([complex(s.x, s.y) for s in sonars], dtype=np.complex128)
        self._sonar_rays = _LocalRays(
            origins[:, None],
            np.exp(1j * (bearings[:, None] + spread)),
            np.repeat(self._sonar_max * 1.05, self._sonar_n),
        )
        farthest = float(np.abs(origins).max()) if self.sonar_count else 0.0
        longest = float(self._sonar_max.max()) if self.sonar_count else 0.0
        self._sonar_reach = longest * 1.05 + farthest + _RING_TRAVEL
        self._sonar_settled = _NEAR_BAND - farthest - _RING_TRAVEL
        # Specular: no echo where |cos(incidence)| = |cross(d, e)| / |e| is under
        # cos(critical angle), i.e. where |cross(d, e)| is under this, per segment.
        e = grid.segments.e
        self._specular_below = math.cos(math.radians(sonar.critical_angle_deg)) * np.hypot(
            e[:, 0], e[:, 1]
        )
        # Infrared rays: from where the sensors sit.
        irs = description.infrared
        self.infrared_count = self._ir_count = len(irs)
        ir_bearings = np.array([s.bearing for s in irs], dtype=np.float64)
        ir_halves = _per_sensor(irs, "half_cone", infrared.half_width_deg)
        ir_spread = _spreads(ir_halves, infrared.rays)
        self._ir_n = ir_spread.shape[1]
        self._ir_min = _per_sensor(irs, "min_range", infrared.min_range)
        self._ir_max = _per_sensor(irs, "max_range", infrared.max_range)
        self._ir_noise = _per_sensor(irs, "noise", infrared.noise)
        self._ir_noisy = bool(np.any(self._ir_noise > 0))
        self._ir_angles = (ir_bearings[:, None] + ir_spread).ravel()
        edge = np.array([complex(s.x, s.y) for s in irs], dtype=np.complex128)
        self._ir_rays = _LocalRays(
            np.repeat(edge, self._ir_n),
            np.exp(1j * self._ir_angles),
            np.repeat(self._ir_max * 1.05, self._ir_n),
        )
        ir_longest = float(self._ir_max.max()) if self._ir_count else 0.0
        self._ir_reach = self.radius + ir_longest + 0.1
        self._ring_and_ir_tmax = np.concatenate([self._sonar_rays.tmax, self._ir_rays.tmax])
        # (a group of one ray would be a matrix-vector product, whose rounding
        # differs from a matrix product's: then the two are placed apart)
        self._ring_and_ir = (
            _RingAndInfrared(self._sonar_rays, self._ir_rays, self._sonar_n)
            if self._sonar_n >= 2 and self._ir_count and self.sonar_count
            else None
        )
        # The bumper probes, bumper major.
        origins_b: list[tuple[float, float]] = []
        dirs_b: list[tuple[float, float]] = []
        starts: list[int] = []
        for bumper in description.bumpers:
            starts.append(len(origins_b))
            for origin, normal in bumper.probes():
                origins_b.append(origin)
                dirs_b.append(normal)
        self.bumper_count = len(starts)
        self._probe_starts = np.array(starts, dtype=np.intp)
        self._probe_points = np.array(origins_b, dtype=np.float64).reshape(-1, 2)
        self._probes = _LocalRays.of(
            self._probe_points, np.array(dirs_b, dtype=np.float64).reshape(-1, 2), bumpers.margin
        )
        self.none_pressed = (False,) * self.bumper_count

    # -- sonar -----------------------------------------------------------------

    def sonar_ranges(self, poses: FloatArray, rng: np.random.Generator | None) -> FloatArray:
        """The ring's readings; ``poses[k]`` is the true pose when sonar ``k`` fired
        (``(count, 3)``), ``rng`` draws the noise (``None``: no noise)."""
        return self._ring(poses, rng, None)[0]

    def ring_and_infrared(
        self, poses: FloatArray, pose: tuple[float, float, float], rng: np.random.Generator | None
    ) -> tuple[FloatArray, FloatArray]:
        """:meth:`sonar_ranges`, and the infrared distances at ``pose`` before noise
        (see :meth:`infrared_distances`), in one cast when ``pose`` is near enough to
        the ring's first one for the ring's segments to cover the infrared."""
        ranges, distances = self._ring(poses, rng, pose)
        return ranges, distances if distances is not None else self.infrared_distances(*pose)

    def _ring(
        self,
        poses: FloatArray,
        rng: np.random.Generator | None,
        pose: tuple[float, float, float] | None,
    ) -> tuple[FloatArray, FloatArray | None]:
        if not self.sonar_count:
            return np.zeros(0), None
        x0, y0 = float(poses[0, 0]), float(poses[0, 1])
        fused = (
            pose is not None
            and self._ir_count > 0
            and math.hypot(pose[0] - x0, pose[1] - y0) <= (_NEAR_BAND - self._ir_reach)
        )
        if fused and self._ring_and_ir is not None:
            assert pose is not None
            rays = self._ring_and_ir.at_poses(poses, pose)
        elif fused:
            assert pose is not None
            infrared = self._ir_rays.at_pose(*pose)
            rays = self._sonar_rays.at_poses(poses)
            rays = Rays(np.concatenate([rays.rows, infrared.rows]), self._ring_and_ir_tmax)
        else:
            rays = self._sonar_rays.at_poses(poses)
        near = self.grid.near(x0, y0, _NEAR_BAND)
        far = self.grid.near(x0, y0, self._sonar_reach)
        t, hit, denom = cast_banded(rays, near, far, self._sonar_settled)
        count = len(self._sonar_rays.tmax)
        distances = self._per_infrared(t[count:].copy()) if fused else None
        t, hit, denom = t[:count], hit[:count], denom[:count]
        if self.sonar.specular and len(far):
            np.abs(denom, out=denom)
            t[denom < self._specular_below.take(hit)] = np.inf
        ranges: FloatArray = np.minimum.reduceat(t, self._sonar_starts)
        if rng is not None:
            draws = rng.standard_normal(self.sonar_count)
            if self._sonar_noisy:
                draws *= self._sonar_noise
                draws += 1.0
                ranges *= draws
        np.maximum(ranges, self._sonar_min, out=ranges)
        ranges[ranges > self._sonar_max] = np.inf
        return ranges, distances

    # -- infrared ----------------------------------------------------------------

    def infrared_ranges(
        self, x: float, y: float, heading: float, rng: np.random.Generator | None
    ) -> FloatArray:
        return self.infrared_reading(self.infrared_distances(x, y, heading), rng)

    def infrared_distances(self, x: float, y: float, heading: float) -> FloatArray:
        """How far each infrared sensor's nearest wall is, before noise (``inf``:
        none within its reach)."""
        if not self._ir_count:
            return np.zeros(0)
        rays = self._ir_rays.at_pose(x, y, heading)
        return self._per_infrared(cast_distance(rays, self.grid.near(x, y, self._ir_reach)))

    def _per_infrared(self, t: FloatArray) -> FloatArray:
        return t if self._ir_n == 1 else t.reshape(self._ir_count, self._ir_n).min(axis=1)

    def infrared_reading(
        self, distances: FloatArray, rng: np.random.Generator | None
    ) -> FloatArray:
        """The readings from :meth:`infrared_distances` (changed in place): noise
        drawn from ``rng`` (``None``: no noise), then clamped to the sensors' range."""
        ranges = distances
        if not self._ir_count:
            return ranges
        if rng is not None:
            draws = rng.standard_normal(self._ir_count)
            if self._ir_noisy:
                draws *= self._ir_noise
                ranges += draws
        np.maximum(ranges, self._ir_min, out=ranges)
        ranges[ranges > self._ir_max] = np.inf
        return ranges

    # -- body --------------------------------------------------------------------

    def _near_body(self, x: float, y: float) -> Candidates:
        return self.grid.near(x, y, self._body_reach)

    def contact(self, x: float, y: float, heading: float) -> NDArray[np.intp]:
        """Segments (world indices) that the body's edges cross at this pose."""
        cand = self._near_body(x, y)
        if len(cand) == 0:
            return np.zeros(0, dtype=np.intp)
        t, hit = cast(self._edges.at_pose(x, y, heading), cand)
        return np.asarray(hit[np.isfinite(t)])

    def clearance(self, x: float, y: float, heading: float) -> float:
        """How far the body's outline is from the nearest wall at this pose (0 when
        one crosses it), or :data:`_CLEAR_REACH` if that is less.  While the body
        has moved less than this minus the bumpers' margin, neither the contact
        test nor a bumper can find a wall: the caller may skip both."""
        index = self.grid.near(x, y, self.radius + _CLEAR_REACH).index
        seg = self.grid.segments
        corners = to_world((x, y, heading), self._corners)
        return min(_CLEAR_REACH, outline_distance(corners, seg.a[index], seg.b[index]))

    def bumpers(self, x: float, y: float, heading: float) -> NDArray[np.bool_]:
        """Which of the bumpers touch a wall at this pose."""
        if not self.bumper_count:
            return np.zeros(0, dtype=np.bool_)
        cand = self.grid.near(x, y, self._body_reach + self.bumper.margin)
        t = cast_distance(self._probes.at_pose(x, y, heading), cand)
        return np.asarray(np.logical_or.reduceat(np.isfinite(t), self._probe_starts))

    def nearest_bumper(self, u: float, v: float) -> int | None:
        """The bumper whose probes are nearest to where the ray from the centre
        towards ``(u, v)`` (robot frame) leaves the body (``None``: no bumpers)."""
        if not self.bumper_count:
            return None
        ex, ey = self.description.edge_point(math.atan2(v, u))
        d = np.hypot(self._probe_points[:, 0] - ex, self._probe_points[:, 1] - ey)
        nearest = np.minimum.reduceat(d, self._probe_starts)
        return int(np.argmin(nearest))


class _LocalRays:
    """Rays in the robot frame, as the rows of :class:`~.geometry.Rays`: origins
    ``o`` and unit (or edge) directions ``d`` given as complex numbers (``o``
    broadcasts against ``d``).  Placing them at a pose is one matrix product with
    :func:`~.geometry.pose_matrix`."""

    __slots__ = ("rows", "tmax")

    def __init__(self, o: NDArray[Any], d: NDArray[Any], tmax: float | FloatArray) -> None:
        o, d = np.broadcast_arrays(np.asarray(o, np.complex128), np.asarray(d, np.complex128))
        o, d = o.ravel(), d.ravel()
        origins, dirs = np.stack([o.real, o.imag], axis=1), np.stack([d.real, d.imag], axis=1)
        rays = Rays.of(origins, dirs, np.full(d.size, tmax))
        self.rows, self.tmax = rays.rows, rays.tmax

    @classmethod
    def of(cls, origins: FloatArray, dirs: FloatArray, tmax: float | FloatArray) -> _LocalRays:
        return cls(origins[:, 0] + 1j * origins[:, 1], dirs[:, 0] + 1j * dirs[:, 1], tmax)

    def at_pose(self, x: float, y: float, heading: float) -> Rays:
        return Rays(self.rows @ pose_matrix(x, y, heading), self.tmax)

    def at_poses(self, poses: FloatArray) -> Rays:
        """The rays split into ``len(poses)`` equal consecutive groups, group ``k``
        placed at ``poses[k]``."""
        groups = self.rows.reshape(len(poses), -1, 6)
        return Rays(np.matmul(groups, pose_matrices(poses)).reshape(-1, 6), self.tmax)


class _RingAndInfrared:
    """The ring's rays and the infrared's placed in one stacked matrix product: each
    sonar's group of rays at the pose it fired from, the infrared's (padded to whole
    groups) at the reading's pose.  The rows are exactly those of
    :meth:`_LocalRays.at_poses` and :meth:`_LocalRays.at_pose` joined (each a BLAS
    matrix product of at least two rows by a pose matrix, as there), built with no
    joining and in memory kept from one call to the next."""

    __slots__ = ("_features", "_local", "_matrices", "_out", "_placed", "_rays", "_take")

    def __init__(self, sonar: _LocalRays, infrared: _LocalRays, per_group: int) -> None:
        sonar_rays, infrared_rays = len(sonar.tmax), len(infrared.tmax)
        sonars = sonar_rays // per_group
        infrared_groups = -(-infrared_rays // per_group)
        groups = sonars + infrared_groups
        count = sonar_rays + infrared_rays
        local = np.zeros((groups * per_group, 6))
        local[:sonar_rays] = sonar.rows
        local[sonar_rays:count] = infrared.rows
        self._local = local.reshape(groups, per_group, 6)
        self._out = np.empty_like(self._local)
        # the rays returned: rows in the product's output (but the padding)
        tmax = np.concatenate([sonar.tmax, infrared.tmax])
        self._rays = Rays(self._out.reshape(-1, 6)[:count], tmax)
        # features of the sonars' poses, then the infrared's; group g's matrix is
        # gathered from its pose's row
        self._features = np.zeros((sonars + 1, POSE_FEATURES))
        self._features[:, 7] = 1.0  # (the constant features: 0 and 1)
        pose_of_group = np.minimum(np.arange(groups), sonars)
        self._take = pose_of_group[:, None] * POSE_FEATURES + pose_take()[None, :]
        self._matrices = np.empty(self._take.shape)  # each group's pose matrix, flattened
        self._placed = self._matrices.reshape(-1, 6, 6)

    def at_poses(self, poses: FloatArray, pose: tuple[float, float, float]) -> Rays:
        """Sonar ``k``'s rays at ``poses[k]``, then the infrared's at ``pose`` (valid
        until the next call: the rows are rewritten in place)."""
        features = self._features
        pose_features_of(poses, features[:-1])
        features[-1] = pose_features(*pose)
        pose_matrices_of(features, self._take, out=self._matrices)
        np.matmul(self._local, self._placed, out=self._out)
        return self._rays


# -- cliff sensors and wheel drops (the Create 2's) ----------------------------------


def cliff_points(description: RobotDescription) -> FloatArray:
    """Where each cliff sensor looks down, robot frame: ``max_range`` ahead of its
    place along its bearing (a sensor sees the edge just before it is over it)."""
    return np.array(
        [
            (s.x + s.max_range * math.cos(s.bearing), s.y + s.max_range * math.sin(s.bearing))
            for s in description.cliffs
        ],
        dtype=float,
    ).reshape(-1, 2)


def wheel_points(description: RobotDescription) -> FloatArray:
    """The drive wheels' contact points, robot frame: (left, right)."""
    half = description.drive.wheel_base / 2
    return np.array([(0.0, half), (0.0, -half)])


def cliffs_seen(
    world: World, description: RobotDescription, pose: tuple[float, float, float]
) -> tuple[bool, ...]:
    """Each cliff sensor of ``description`` at ``pose``: True over a drop-off of
    ``world`` (its ``cliffs`` areas)."""
    return tuple(bool(b) for b in world.over_cliff(to_world(pose, cliff_points(description))))


def wheels_dropped(
    world: World, description: RobotDescription, pose: tuple[float, float, float]
) -> tuple[bool, ...]:
    """(left, right): True for a wheel over a drop-off (its wheel-drop switch)."""
    return tuple(bool(b) for b in world.over_cliff(to_world(pose, wheel_points(description))))
