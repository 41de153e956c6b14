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
from typing import Annotated

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from ..robot import INFRARED_COUNT, SONAR_COUNT, sonar_angles
from .geometry import Candidates, FloatArray, SegmentGrid, cast, incidence_cos, rectangle, rotate
from .kinematics import DriveConfig

_CONFIG = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]

BUMPER_COUNT = 8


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
    ring_radius: NonNegative = 0.25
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
        # Sonar rays in the robot frame: origins on the ring, angles per cone.
        bearings = np.array(sonar_angles(SONAR_COUNT))
        spread = _spread(sonar.half_width_deg, sonar.rays_per_cone)
        self._sonar_n = len(spread)
        self._sonar_angles = (bearings[:, None] + spread[None, :]).ravel()
        ring = sonar.ring_radius * np.stack([np.cos(bearings), np.sin(bearings)], axis=1)
        self._sonar_origins = np.repeat(ring, self._sonar_n, axis=0)
        self._sonar_tmax = np.full(len(self._sonar_angles), sonar.max_range * 1.05)
        self._sonar_reach = sonar.max_range * 1.05 + sonar.ring_radius + 0.5
        self._cos_critical = math.cos(math.radians(sonar.critical_angle_deg))
        # Infrared rays: from the body edge.
        ir_bearings = np.radians(np.array(infrared.bearings_deg))
        ir_spread = _spread(infrared.half_width_deg, infrared.rays)
        self._ir_n = len(ir_spread)
        self._ir_count = len(ir_bearings)
        self._ir_angles = (ir_bearings[:, None] + ir_spread[None, :]).ravel()
        edge = np.array([_edge_point(b, drive.length, drive.width) for b in ir_bearings])
        self._ir_origins = np.repeat(edge.reshape(-1, 2), self._ir_n, axis=0)
        self._ir_tmax = np.full(len(self._ir_angles), infrared.max_range * 1.05)
        self._ir_reach = float(np.hypot(drive.length, drive.width)) / 2 + infrared.max_range + 0.1
        # The body: four edges, and the bumper probes.
        self._corners = rectangle(drive.length, drive.width)
        self._edges = np.roll(self._corners, -1, axis=0) - self._corners
        self._body_reach = float(np.hypot(drive.length, drive.width)) / 2 + 0.1
        self._edge_tmax = np.ones(4)
        origins, dirs = self._bumper_probes(drive.length, drive.width)
        self._probe_origins, self._probe_dirs = origins, dirs
        self._probe_tmax = np.full(len(origins), bumpers.margin)
        self._probes_per_bumper = len(origins) // BUMPER_COUNT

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
        n = self._sonar_n
        x = np.repeat(poses[:, 0], n)
        y = np.repeat(poses[:, 1], n)
        th = np.repeat(poses[:, 2], n)
        c, s = np.cos(th), np.sin(th)
        ox, oy = self._sonar_origins[:, 0], self._sonar_origins[:, 1]
        origins = np.stack([x + c * ox - s * oy, y + s * ox + c * oy], axis=1)
        angles = th + self._sonar_angles
        dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        cand = self.grid.near(float(poses[0, 0]), float(poses[0, 1]), self._sonar_reach)
        t, hit = cast(origins, dirs, self._sonar_tmax, cand)
        if self.sonar.specular:
            t[incidence_cos(dirs, hit, cand) < self._cos_critical] = np.inf
        ranges = t.reshape(SONAR_COUNT, n).min(axis=1)
        if rng is not None:
            draws = rng.standard_normal(SONAR_COUNT)
            if self.sonar.noise > 0:
                ranges = ranges * (1.0 + self.sonar.noise * draws)
        ranges = np.maximum(ranges, self.sonar.min_range)
        ranges[ranges > self.sonar.max_range] = np.inf
        return np.asarray(ranges, dtype=np.float64)

    # -- infrared ----------------------------------------------------------------

    def infrared_ranges(
        self, x: float, y: float, heading: float, rng: np.random.Generator | None
    ) -> FloatArray:
        origins = rotate(self._ir_origins, x, y, heading)
        angles = heading + self._ir_angles
        dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        cand = self.grid.near(x, y, self._ir_reach)
        t, _ = cast(origins, dirs, self._ir_tmax, cand)
        ranges = t.reshape(self._ir_count, self._ir_n).min(axis=1)
        if rng is not None:
            draws = rng.standard_normal(self._ir_count)
            if self.infrared.noise > 0:
                ranges = ranges + self.infrared.noise * draws
        ranges = np.maximum(ranges, self.infrared.min_range)
        ranges[ranges > self.infrared.max_range] = np.inf
        return np.asarray(ranges, dtype=np.float64)

    # -- body --------------------------------------------------------------------

    def _near_body(self, x: float, y: float) -> Candidates:
        return self.grid.near(x, y, self._body_reach)

    def contact(self, x: float, y: float, heading: float) -> NDArray[np.intp]:
        """Segments (world indices) that the body's edges cross at this pose."""
        cand = self._near_body(x, y)
        if len(cand) == 0:
            return np.zeros(0, dtype=np.intp)
        corners = rotate(self._corners, x, y, heading)
        c, s = math.cos(heading), math.sin(heading)
        edges = np.empty_like(self._edges)
        edges[:, 0] = c * self._edges[:, 0] - s * self._edges[:, 1]
        edges[:, 1] = s * self._edges[:, 0] + c * self._edges[:, 1]
        t, hit = cast(corners, edges, self._edge_tmax, cand)
        return np.asarray(cand.index[hit[np.isfinite(t)]])

    def bumpers(self, x: float, y: float, heading: float) -> NDArray[np.bool_]:
        """Which of the eight bumpers touch a wall at this pose."""
        cand = self.grid.near(x, y, self._body_reach + self.bumper.margin)
        origins = rotate(self._probe_origins, x, y, heading)
        dirs = rotate(self._probe_dirs, 0.0, 0.0, heading)
        t, _ = cast(origins, dirs, self._probe_tmax, cand)
        return np.asarray(np.isfinite(t).reshape(BUMPER_COUNT, self._probes_per_bumper).any(axis=1))
