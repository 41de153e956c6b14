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


def cast(
    origins: FloatArray, dirs: FloatArray, tmax: FloatArray, cand: Candidates
) -> tuple[FloatArray, IntArray]:
    """Nearest crossing of each ray with the candidate segments.

    Returns ``(t, hit)``: ``t[r]`` is the ray parameter of the nearest crossing
    (``inf`` when none within ``tmax[r]``) and ``hit[r]`` the position of the
    crossed segment within ``cand`` (meaningless where ``t`` is ``inf``).
    """
    count = len(origins)
    if len(cand) == 0:
        return np.full(count, np.inf), np.zeros(count, dtype=np.intp)
    o1 = np.empty((count, 3))
    o1[:, :2] = origins
    o1[:, 2] = 1.0
    denom = dirs @ cand.n  # cross(d, e)
    num_t = o1 @ cand.na  # cross(a - o, e)
    dperp = np.empty((count, 3))
    dperp[:, 0] = dirs[:, 1]
    dperp[:, 1] = -dirs[:, 0]
    dperp[:, 2] = dirs[:, 0] * origins[:, 1] - dirs[:, 1] * origins[:, 0]
    num_u = dperp @ cand.a1  # cross(a - o, d)
    sign = np.sign(denom)
    num_t *= sign
    num_u *= sign
    np.abs(denom, out=denom)
    valid = (denom > _PARALLEL) & (num_u >= 0.0) & (num_u <= denom) & (num_t >= 0.0)
    valid &= num_t <= tmax[:, None] * denom
    t = np.divide(num_t, denom, out=np.full_like(num_t, np.inf), where=valid)
    hit = np.argmin(t, axis=1)
    return t[np.arange(count), hit], hit


def incidence_cos(dirs: FloatArray, hit: IntArray, cand: Candidates) -> FloatArray:
    """``|cos|`` of the angle between each unit ray and the normal of the segment it hit."""
    if len(cand) == 0:
        return np.ones(len(dirs))
    normals = cand.normals[hit]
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
    o1 = np.hstack([corners, np.ones((len(corners), 1))])
    denom = edges @ cand.n
    num_t = o1 @ cand.na
    dperp = np.stack(
        [edges[:, 1], -edges[:, 0], edges[:, 0] * corners[:, 1] - edges[:, 1] * corners[:, 0]],
        axis=1,
    )
    num_u = dperp @ cand.a1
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
