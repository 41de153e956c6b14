"""The simulated sensors: the sonar ring, the infrared proximity sensors, the
bumpers, and the body's contact test, all as rays cast by :func:`geometry.cast`.

Sonar model (per robot, :class:`SonarConfig`): each of the 24 sonars is a cone of
``half_width_deg`` sampled by ``rays_per_cone`` rays from a point on a ring of
``ring_radius`` around the body centre.  A ray echoes from the first surface it
meets unless the specular rule is on and it meets that surface at more than
``critical_angle_deg`` from the surface normal (it is reflected away: no echo).
The reading is the nearest echo of the cone, times ``1 + noise * N(0, 1)``; a
reading under ``min_range`` reads ``min_range`` (the transducer's blanking), one
over ``max_range`` reads ``inf``.

Infrared: eight narrow beams (one ray each by default) from the body's edge, short
range, additive Gaussian noise.  Bumpers: eight, two per side, counter-clockwise
from the front-left half of the front; each is pressed while a wall is within
``margin`` of its half side.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from ..body import BUMPER_COUNT, RING_RADIUS, to_world
from ..robot import INFRARED_COUNT, SONAR_COUNT, sonar_angles
from .geometry import (
    Candidates,
    FloatArray,
    Rays,
    SegmentGrid,
    cast,
    cast_banded,
    cast_distance,
    outline_distance,
    pose_matrices,
    pose_matrix,
    rectangle,
)
from .kinematics import DriveConfig

_CONFIG = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]


_RING_TRAVEL = 0.5
"""m: how far the body may move while the ring fires (the scan culls segments
around the pose of sonar 0; sonar 23 fires up to this far away)."""
_NEAR_BAND = 4.0
"""m: the sonar ring is cast first against segments this close, then only the rays
that found nothing against the rest (see :func:`geometry.cast_banded`)."""
_CLEAR_REACH = 1.0
"""m: how far :meth:`Sensors.clearance` looks for walls (farther ones read as this)."""


class SonarConfig(BaseModel):
    """The sonar ring; the defaults are a Polaroid 6500 ring of the 1990s."""

    model_config = _CONFIG
    rays_per_cone: Annotated[int, Field(ge=1, le=64)] = 5
    half_width_deg: Annotated[float, Field(ge=0, lt=90)] = 15.0
    min_range: NonNegative = 0.15
    max_range: Positive = 10.7
    noise: NonNegative = 0.01
    """standard deviation relative to the reading; 0 turns noise off"""
    specular: bool = True
    critical_angle_deg: Annotated[float, Field(gt=0, le=90)] = 40.0
    ring_radius: NonNegative = RING_RADIUS
    fire_interval: NonNegative = 0.0125
    """seconds between two sonars firing: the ring takes 24 times this (0.3 s)"""


class InfraredConfig(BaseModel):
    """The eight infrared proximity sensors, on the body's edge."""

    model_config = _CONFIG
    bearings_deg: tuple[float, ...] = tuple(45.0 * i for i in range(INFRARED_COUNT))
    rays: Annotated[int, Field(ge=1, le=16)] = 1
    half_width_deg: Annotated[float, Field(ge=0, lt=90)] = 2.0
    min_range: NonNegative = 0.03
    max_range: Positive = 0.8
    noise: NonNegative = 0.01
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


def _edge_point(bearing: float, length: float, width: float) -> tuple[float, float]:
    """Where a ray from the body centre at ``bearing`` leaves the rectangle."""
    c, s = math.cos(bearing), math.sin(bearing)
    r = min(
        length / 2 / abs(c) if abs(c) > 1e-12 else math.inf,
        width / 2 / abs(s) if abs(s) > 1e-12 else math.inf,
    )
    return r * c, r * s


class Sensors:
    """Casts every sensor of one robot in one world.  Pure geometry and arithmetic:
    the caller passes the true poses and the random generator."""

    def __init__(
        self,
        grid: SegmentGrid,
        drive: DriveConfig,
        sonar: SonarConfig,
        infrared: InfraredConfig,
        bumpers: BumperConfig,
    ) -> None:
        self.grid = grid
        self.drive = drive
        self.sonar = sonar
        self.infrared = infrared
        self.bumper = bumpers
        # Sonar rays in the robot frame: origins on the ring, angles per cone.  Laid
        # out sonar major: ray ``j`` of sonar ``k`` is ray ``k * rays per cone + j``,
        # so that each sonar's rays are placed at the pose it fired from.
        bearings = np.array(sonar_angles(SONAR_COUNT))
        spread = _spread(sonar.half_width_deg, sonar.rays_per_cone)
        self._sonar_n = len(spread)
        self._sonar_rays = _LocalRays(
            sonar.ring_radius * np.exp(1j * bearings)[:, None],
            np.exp(1j * (bearings[:, None] + spread[None, :])),
            sonar.max_range * 1.05,
        )
        self._sonar_reach = sonar.max_range * 1.05 + sonar.ring_radius + _RING_TRAVEL
        self._sonar_settled = _NEAR_BAND - sonar.ring_radius - _RING_TRAVEL
        # Specular: no echo where |cos(incidence)| = |cross(d, e)| / |e| is under
        # cos(critical angle), i.e. where |cross(d, e)| is under this, per segment.
        e = grid.segments.e
        self._specular_below = math.cos(math.radians(sonar.critical_angle_deg)) * np.hypot(
            e[:, 0], e[:, 1]
        )
        # Infrared rays: from the body edge.
        ir_bearings = np.radians(np.array(infrared.bearings_deg))
        ir_spread = _spread(infrared.half_width_deg, infrared.rays)
        self._ir_n = len(ir_spread)
        self._ir_count = len(ir_bearings)
        self._ir_angles = (ir_bearings[:, None] + ir_spread[None, :]).ravel()
        edge = np.array([complex(*_edge_point(b, drive.length, drive.width)) for b in ir_bearings])
        self._ir_rays = _LocalRays(
            np.repeat(edge, self._ir_n), np.exp(1j * self._ir_angles), infrared.max_range * 1.05
        )
        self._ir_reach = float(np.hypot(drive.length, drive.width)) / 2 + infrared.max_range + 0.1
        self._ring_and_ir_tmax = np.concatenate([self._sonar_rays.tmax, self._ir_rays.tmax])
        # The body: four edges, and the bumper probes.
        corners = rectangle(drive.length, drive.width)
        self._corners = corners
        self.radius = float(np.hypot(drive.length, drive.width)) / 2
        """m: the body's half-diagonal, the farthest any point of it is from the centre"""
        self._edges = _LocalRays.of(corners, np.roll(corners, -1, axis=0) - corners, 1.0)
        self._body_reach = float(np.hypot(drive.length, drive.width)) / 2 + 0.1
        origins, dirs = self._bumper_probes(drive.length, drive.width)
        self._probes = _LocalRays.of(origins, dirs, bumpers.margin)
        self._probes_per_bumper = len(origins) // BUMPER_COUNT
        self.none_pressed = (False,) * BUMPER_COUNT

    @staticmethod
    def _bumper_probes(length: float, width: float) -> tuple[FloatArray, FloatArray]:
        """Four outward probes along each half side, bumper 0 = front-left half of
        the front, then counter-clockwise."""
        hx, hy = length / 2, width / 2
        fractions = (0.15, 0.5, 0.85, 1.0)
        origins: list[tuple[float, float]] = []
        dirs: list[tuple[float, float]] = []
        # (side centre, side half-extent direction to the bumper's end, outward normal)
        halves = [
            ((hx, 0), (0, hy), (1, 0)),
            ((0, hy), (hx, 0), (0, 1)),
            ((0, hy), (-hx, 0), (0, 1)),
            ((-hx, 0), (0, hy), (-1, 0)),
            ((-hx, 0), (0, -hy), (-1, 0)),
            ((0, -hy), (-hx, 0), (0, -1)),
            ((0, -hy), (hx, 0), (0, -1)),
            ((hx, 0), (0, -hy), (1, 0)),
        ]
        for (cx, cy), (ex, ey), normal in halves:
            for f in fractions:
                origins.append((cx + f * ex, cy + f * ey))
                dirs.append(normal)
        return np.array(origins, dtype=np.float64), np.array(dirs, dtype=np.float64)

    # -- sonar -----------------------------------------------------------------

    def sonar_ranges(self, poses: FloatArray, rng: np.random.Generator | None) -> FloatArray:
        """The ring's 24 readings; ``poses[k]`` is the true pose when sonar ``k``
        fired (``(24, 3)``), ``rng`` draws the noise (``None``: no noise)."""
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
        rays = self._sonar_rays.at_poses(poses)
        x0, y0 = float(poses[0, 0]), float(poses[0, 1])
        fused = pose is not None and math.hypot(pose[0] - x0, pose[1] - y0) <= (
            _NEAR_BAND - self._ir_reach
        )
        if fused:
            assert pose is not None
            infrared = self._ir_rays.at_pose(*pose)
            rays = Rays(np.concatenate([rays.rows, infrared.rows]), self._ring_and_ir_tmax)
        near = self.grid.near(x0, y0, _NEAR_BAND)
        far = self.grid.near(x0, y0, self._sonar_reach)
        t, hit, denom = cast_banded(rays, near, far, self._sonar_settled)
        count = len(self._sonar_rays.tmax)
        distances = self._per_infrared(t[count:].copy()) if fused else None
        t, hit, denom = t[:count], hit[:count], denom[:count]
        if self.sonar.specular and len(far):
            np.abs(denom, out=denom)
            t[denom < self._specular_below[hit]] = np.inf
        ranges: FloatArray = t.reshape(SONAR_COUNT, self._sonar_n).min(axis=1)
        if rng is not None:
            draws = rng.standard_normal(SONAR_COUNT)
            if self.sonar.noise > 0:
                draws *= self.sonar.noise
                draws += 1.0
                ranges *= draws
        np.maximum(ranges, self.sonar.min_range, out=ranges)
        ranges[ranges > self.sonar.max_range] = np.inf
        return ranges, distances

    # -- infrared ----------------------------------------------------------------

    def infrared_ranges(
        self, x: float, y: float, heading: float, rng: np.random.Generator | None
    ) -> FloatArray:
        return self.infrared_reading(self.infrared_distances(x, y, heading), rng)

    def infrared_distances(self, x: float, y: float, heading: float) -> FloatArray:
        """How far each infrared sensor's nearest wall is, before noise (``inf``:
        none within its reach)."""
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
        if rng is not None:
            draws = rng.standard_normal(self._ir_count)
            if self.infrared.noise > 0:
                draws *= self.infrared.noise
                ranges += draws
        np.maximum(ranges, self.infrared.min_range, out=ranges)
        ranges[ranges > self.infrared.max_range] = np.inf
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
        """Which of the eight bumpers touch a wall at this pose."""
        cand = self.grid.near(x, y, self._body_reach + self.bumper.margin)
        t = cast_distance(self._probes.at_pose(x, y, heading), cand)
        return np.asarray(np.isfinite(t).reshape(BUMPER_COUNT, self._probes_per_bumper).any(axis=1))


class _LocalRays:
    """Rays in the robot frame, as the rows of :class:`~.geometry.Rays`: origins
    ``o`` and unit (or edge) directions ``d`` given as complex numbers (``o``
    broadcasts against ``d``).  Placing them at a pose is one matrix product with
    :func:`~.geometry.pose_matrix`."""

    __slots__ = ("rows", "tmax")

    def __init__(self, o: NDArray[Any], d: NDArray[Any], tmax: float) -> None:
        o, d = np.broadcast_arrays(np.asarray(o, np.complex128), np.asarray(d, np.complex128))
        o, d = o.ravel(), d.ravel()
        origins, dirs = np.stack([o.real, o.imag], axis=1), np.stack([d.real, d.imag], axis=1)
        rays = Rays.of(origins, dirs, np.full(d.size, tmax))
        self.rows, self.tmax = rays.rows, rays.tmax

    @classmethod
    def of(cls, origins: FloatArray, dirs: FloatArray, tmax: float) -> _LocalRays:
        return cls(origins[:, 0] + 1j * origins[:, 1], dirs[:, 0] + 1j * dirs[:, 1], tmax)

    def at_pose(self, x: float, y: float, heading: float) -> Rays:
        return Rays(self.rows @ pose_matrix(x, y, heading), self.tmax)

    def at_poses(self, poses: FloatArray) -> Rays:
        """The rays split into ``len(poses)`` equal consecutive groups, group ``k``
        placed at ``poses[k]``."""
        groups = self.rows.reshape(len(poses), -1, 6)
        return Rays(np.matmul(groups, pose_matrices(poses)).reshape(-1, 6), self.tmax)
