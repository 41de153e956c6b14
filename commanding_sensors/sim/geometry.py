"""Geometry as array work: the world's wall segments, a grid that culls them by
distance, and one ray caster for every sensor and for the body's collision check.

Everything here is plain numpy on float64 arrays; there is no per-ray Python loop.
A *ray* is an origin ``o``, a direction ``d`` and a length limit ``tmax``: it hits
segment ``a -> b`` at ``o + t d`` with ``0 <= t <= tmax``.  Sonar and infrared rays
have unit directions (``t`` is a distance in metres); a body edge is a ray whose
direction is the edge vector and whose ``tmax`` is 1.

The caster writes the crossings of all rays with all candidate segments as three
small matrix products (homogeneous coordinates), so that a full sonar ring against
fifty segments is a handful of numpy calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

_PARALLEL = 1e-12
"""Below this |cross(d, e)| a ray and a segment count as parallel (no crossing)."""
_TINY = 1e-280
_PENALTY = 1e300
_MISS = 1e200
_ONE_PASS = 64
"""Up to this many candidate segments, :func:`cast_banded` casts in one pass."""
"""Ray parameters this large are not crossings (parallel pairs, penalised ones)."""


@dataclass(frozen=True)
class Segments:
    """Wall segments ``a[i] -> b[i]`` with the world entry each came from."""

    a: FloatArray
    b: FloatArray
    labels: tuple[str, ...]
    e: FloatArray = field(init=False)
    normals: FloatArray = field(init=False)
    """Unit normals, one per segment (either side: incidence uses ``|cos|``)."""

    def __post_init__(self) -> None:
        e = self.b - self.a
        length = np.hypot(e[:, 0], e[:, 1])
        normals = np.stack([-e[:, 1], e[:, 0]], axis=1) / np.maximum(length, 1e-300)[:, None]
        object.__setattr__(self, "e", e)
        object.__setattr__(self, "normals", normals)

    @classmethod
    def from_list(
        cls, items: list[tuple[tuple[float, float], tuple[float, float], str]]
    ) -> Segments:
        a = np.array([p for p, _, _ in items], dtype=np.float64).reshape(-1, 2)
        b = np.array([q for _, q, _ in items], dtype=np.float64).reshape(-1, 2)
        return cls(a, b, tuple(label for _, _, label in items))

    def __len__(self) -> int:
        return len(self.labels)


@dataclass(frozen=True)
class Candidates:
    """A subset of segments, laid out for :func:`cast`.

    ``n`` is ``[ey; -ex; 0]`` and ``na`` is ``[-ey, ex, k]`` with
    ``k = cross(a, e)``, so that ``cross(a - o, e) = [o, 1] @ na`` and
    ``cross(d, e) = d @ n[:2]``; ``a1`` is ``[ax; ay; 1]``.
    """

    index: IntArray
    n: FloatArray
    na: FloatArray
    a1: FloatArray
    normals: FloatArray

    @classmethod
    def of(cls, segments: Segments, index: IntArray) -> Candidates:
        a = segments.a[index]
        e = segments.e[index]
        k = a[:, 0] * e[:, 1] - a[:, 1] * e[:, 0]
        n = np.stack([e[:, 1], -e[:, 0]])
        na = np.stack([-e[:, 1], e[:, 0], k])
        a1 = np.stack([a[:, 0], a[:, 1], np.ones(len(index))])
        return cls(index, n, na, a1, segments.normals[index])

    def __len__(self) -> int:
        return len(self.index)


class SegmentGrid:
    """A uniform grid over the segments: which segments can matter within a radius
    of a point, answered per grid cell and cached, so a step costs one dict lookup.

    A segment belongs to a query of radius ``r`` from cell ``c`` when its distance to
    the cell's centre is at most ``r`` plus the cell's half-diagonal; the answer is
    therefore a superset of what a point anywhere in the cell needs.
    """

    def __init__(self, segments: Segments, cell: float = 1.0) -> None:
        self.segments = segments
        self.cell = cell
        self._cache: dict[tuple[int, int, float], Candidates] = {}
        self._all = Candidates.of(segments, np.arange(len(segments), dtype=np.intp))

    def near(self, x: float, y: float, radius: float) -> Candidates:
        if not math.isfinite(radius):
            return self._all
        i, j = math.floor(x / self.cell), math.floor(y / self.cell)
        key = (i, j, radius)
        found = self._cache.get(key)
        if found is None:
            centre = np.array([(i + 0.5) * self.cell, (j + 0.5) * self.cell])
            reach = radius + self.cell * math.sqrt(0.5)
            dist = point_segment_distance(centre, self.segments.a, self.segments.b)
            found = Candidates.of(self.segments, np.flatnonzero(dist <= reach))
            self._cache[key] = found
        return found


def point_segment_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distance from point ``p`` to each segment ``a[i] -> b[i]``."""
    e = b - a
    ee = np.einsum("ij,ij->i", e, e)
    t = np.clip(np.einsum("ij,ij->i", p - a, e) / np.maximum(ee, 1e-300), 0.0, 1.0)
    closest = a + t[:, None] * e
    return np.asarray(np.hypot(closest[:, 0] - p[0], closest[:, 1] - p[1]))


@dataclass(frozen=True)
class Rays:
    """Rays in the homogeneous layout :func:`cast` works on: ``o1 = [ox, oy, 1]``,
    ``d = [dx, dy]``, ``dperp = [dy, -dx, cross(d, o)]``, and ``tmax``."""

    o1: FloatArray
    d: FloatArray
    dperp: FloatArray
    tmax: FloatArray

    @classmethod
    def of(cls, origins: FloatArray, dirs: FloatArray, tmax: FloatArray) -> Rays:
        count = len(origins)
        o1 = np.empty((count, 3))
        o1[:, :2] = origins
        o1[:, 2] = 1.0
        dperp = np.empty((count, 3))
        dperp[:, 0] = dirs[:, 1]
        dperp[:, 1] = -dirs[:, 0]
        dperp[:, 2] = dirs[:, 0] * origins[:, 1] - dirs[:, 1] * origins[:, 0]
        return cls(o1, np.ascontiguousarray(dirs, dtype=np.float64), dperp, tmax)

    def __len__(self) -> int:
        return len(self.tmax)

    def subset(self, index: IntArray) -> Rays:
        return Rays(self.o1[index], self.d[index], self.dperp[index], self.tmax[index])


def pose_matrices(poses: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """For robot poses ``(P, 3)``: matrices ``A (P,3,3)``, ``Rt (P,2,2)``,
    ``B (P,3,3)`` that carry robot-frame rays to the world frame by right
    multiplication: ``o1 @ A``, ``d @ Rt``, ``dperp @ B``."""
    x, y, th = poses[:, 0], poses[:, 1], poses[:, 2]
    c, s = np.cos(th), np.sin(th)
    count = len(poses)
    a = np.zeros((count, 3, 3))
    a[:, 0, 0] = c
    a[:, 0, 1] = s
    a[:, 1, 0] = -s
    a[:, 1, 1] = c
    b = a.copy()
    a[:, 2, 0] = x
    a[:, 2, 1] = y
    a[:, 2, 2] = 1.0
    b[:, 0, 2] = -(c * x + s * y)
    b[:, 1, 2] = s * x - c * y
    b[:, 2, 2] = 1.0
    return a, np.ascontiguousarray(a[:, :2, :2]), b


def cast(rays: Rays, cand: Candidates) -> tuple[FloatArray, IntArray]:
    """Nearest crossing of each ray with the candidate segments.

    Returns ``(t, hit)``: ``t[r]`` is the ray parameter of the nearest crossing
    (``inf`` when none within ``tmax[r]``) and ``hit[r]`` the world index of the
    crossed segment (meaningless where ``t`` is ``inf``).

    The hot path avoids masked assignment and ``np.where`` (both slow on large
    boolean masks): a crossing outside the segment or behind the ray is pushed out
    of the minimum by adding a huge penalty.  An exactly parallel pair gets a tiny
    denominator instead of zero, so its parameters are huge and never win.
    """
    count = len(rays)
    if len(cand) == 0:
        return np.full(count, np.inf), np.zeros(count, dtype=np.intp)
    denom = rays.d @ cand.n  # cross(d, e)
    denom += _TINY  # changes no nonzero value; makes an exact zero tiny
    t = rays.o1 @ cand.na  # cross(a - o, e)
    t /= denom
    u = rays.dperp @ cand.a1  # cross(a - o, d)
    u /= denom
    outside = (t < 0.0) | (u < 0.0) | (u > 1.0)
    t += outside * _PENALTY
    hit = np.argmin(t, axis=1)
    best = t[np.arange(count), hit]
    best[(best > rays.tmax) | (best >= _MISS)] = np.inf
    return best, cand.index[hit]


def cast_banded(
    rays: Rays, near: Candidates, far: Candidates, settled: float
) -> tuple[FloatArray, IntArray]:
    """:func:`cast` in two passes: every ray against the ``near`` segments, then only
    the rays that found nothing closer than ``settled`` against the ``far`` ones.

    Correct when every segment missing from ``near`` is farther than ``settled``
    from every ray origin (the caller picks ``settled`` so): a crossing found at
    ``t <= settled`` cannot be beaten by such a segment.  When ``far`` is small
    one pass against it is cheaper, and that is what happens.
    """
    if len(far) <= _ONE_PASS:
        return cast(rays, far)
    t, hit = cast(rays, near)
    open_rays = np.flatnonzero(t > settled)
    if len(open_rays):
        t2, hit2 = cast(rays.subset(open_rays), far)
        t[open_rays] = t2
        hit[open_rays] = hit2
    return t, hit


def incidence_cos(dirs: FloatArray, hit: IntArray, segments: Segments) -> FloatArray:
    """``|cos|`` of the angle between each unit ray and the normal of the segment it
    hit (``hit``: world indices, as :func:`cast` returns them)."""
    if len(segments) == 0:
        return np.ones(len(dirs))
    normals = segments.normals[hit]
    return np.asarray(np.abs(dirs[:, 0] * normals[:, 0] + dirs[:, 1] * normals[:, 1]))


def rotate(points: FloatArray, x: float, y: float, heading: float) -> FloatArray:
    """Robot-frame points ``(N, 2)`` to world frame at pose ``(x, y, heading)``."""
    c, s = math.cos(heading), math.sin(heading)
    out = np.empty_like(points)
    out[:, 0] = x + c * points[:, 0] - s * points[:, 1]
    out[:, 1] = y + s * points[:, 0] + c * points[:, 1]
    return out


def rectangle(length: float, width: float) -> FloatArray:
    """Corners of a ``length x width`` rectangle centred on the origin and facing
    +x, counter-clockwise from the front-right corner."""
    hx, hy = length / 2, width / 2
    return np.array([[hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]], dtype=np.float64)


def polygon_overlaps(corners: FloatArray, segments: Segments) -> IntArray:
    """Indices of segments that cross or lie inside the convex polygon ``corners``
    (world frame, counter-clockwise).  Not on a hot path: used to validate poses."""
    if len(segments) == 0:
        return np.zeros(0, dtype=np.intp)
    edges = np.roll(corners, -1, axis=0) - corners
    cand = Candidates.of(segments, np.arange(len(segments), dtype=np.intp))
    rays = Rays.of(corners, edges, np.ones(len(corners)))
    denom = rays.d @ cand.n
    num_t = rays.o1 @ cand.na
    num_u = rays.dperp @ cand.a1
    sign = np.sign(denom)
    num_t, num_u, denom = num_t * sign, num_u * sign, np.abs(denom)
    crossing = (denom > _PARALLEL) & (num_u >= 0) & (num_u <= denom) & (num_t >= 0)
    crossing &= num_t <= denom
    crosses = crossing.any(axis=0)
    inside = _inside_convex(segments.a, corners) | _inside_convex(segments.b, corners)
    return np.flatnonzero(crosses | inside)


def _inside_convex(points: FloatArray, corners: FloatArray) -> NDArray[np.bool_]:
    edges = np.roll(corners, -1, axis=0) - corners
    rel = points[:, None, :] - corners[None, :, :]
    cross = edges[None, :, 0] * rel[:, :, 1] - edges[None, :, 1] * rel[:, :, 0]
    return np.asarray((cross >= 0).all(axis=1))


def inside_polygon(point: tuple[float, float], corners: FloatArray) -> bool:
    """Whether ``point`` lies inside the convex counter-clockwise polygon ``corners``."""
    return bool(_inside_convex(np.array([point], dtype=np.float64), corners)[0])
