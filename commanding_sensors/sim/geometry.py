"""Geometry as array work: the world's wall segments, a grid that culls them by
distance, and one ray caster for every sensor and for the body's collision check.

Everything here is plain numpy on float64 arrays; there is no per-ray Python loop.
A *ray* is an origin ``o``, a direction ``d`` and a length limit ``tmax``: it hits
segment ``a -> b`` at ``o + t d`` with ``0 <= t <= tmax``.  Sonar and infrared rays
have unit directions (``t`` is a distance in metres); a body edge is a ray whose
direction is the edge vector and whose ``tmax`` is 1.

The caster writes the crossings of all rays with all candidate segments as one
matrix product: each ray is a row ``[ox, oy, dx, dy, cross(d, o), 1]`` and each
candidate set carries, once, the matrix that turns those rows into the four cross
products a crossing needs (see :class:`Candidates`), so that a full sonar ring
against fifty segments is a handful of numpy calls.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

_PARALLEL = 1e-12
"""Below this |cross(d, e)| a ray and a segment count as parallel (no crossing)."""
_TINY = 1e-280
"""Added to every ``cross(d, e)``: changes no nonzero value, makes an exact zero tiny
(so an exactly parallel pair has a huge ray parameter instead of a division by 0)."""
_PENALTY = 1e300
"""Added to the ray parameter of a crossing outside its segment: it never wins."""
_ONE_PASS = 64
"""Up to this many candidate segments, :func:`cast_banded` casts in one pass."""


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

    ``block`` is a stack of four ``(6, m)`` matrices: a ray row ``[ox, oy, dx, dy, c,
    1]`` (with ``c = cross(d, o)``) times ``block[k]`` gives, for each of the ``m``
    segments ``a -> b`` (``e = b - a``):

    - ``cross(d, e)`` (plus :data:`_TINY`), the denominator;
    - ``cross(a - o, e)``, so that the ray parameter is ``t = cross(a - o, e) / cross(d, e)``;
    - ``cross(a - o, d)`` and ``cross(d, b - o)``: the ray's line separates ``a``
      from ``b`` (the crossing lies on the segment, ends included) exactly when
      these two do not have strictly opposite signs.
    """

    index: IntArray
    block: FloatArray
    normals: FloatArray

    @classmethod
    def of(cls, segments: Segments, index: IntArray) -> Candidates:
        a = segments.a[index]
        b = segments.b[index]
        e = segments.e[index]
        block = np.zeros((4, 6, len(index)))
        ax, ay, bx, by, ex, ey = a[:, 0], a[:, 1], b[:, 0], b[:, 1], e[:, 0], e[:, 1]
        # rows: ox, oy, dx, dy, c = cross(d, o), 1
        block[0, 2], block[0, 3], block[0, 5] = ey, -ex, _TINY  # cross(d, e)
        block[1, 0], block[1, 1], block[1, 5] = -ey, ex, ax * ey - ay * ex  # cross(a - o, e)
        block[2, 2], block[2, 3], block[2, 4] = -ay, ax, 1.0  # cross(a - o, d)
        block[3, 2], block[3, 3], block[3, 4] = by, -bx, -1.0  # cross(d, b - o)
        return cls(index, block, segments.normals[index])

    def __len__(self) -> int:
        return len(self.index)


class SegmentGrid:
    """A uniform grid over the segments: which segments can matter within a radius
    of a point, answered per grid cell and cached, so a step costs one dict lookup.

    A segment belongs to a query of radius ``r`` from cell ``c`` when its distance to
    the cell's centre is at most ``r`` plus the cell's half-diagonal; the answer is
    therefore a superset of what a point anywhere in the cell needs.  The cache
    keeps at most ``cache_size`` answers (the oldest go first), so a robot roaming a
    large world for hours does not fill memory with every cell it ever crossed.
    """

    def __init__(self, segments: Segments, cell: float = 1.0, cache_size: int = 1024) -> None:
        self.segments = segments
        self.cell = cell
        self.cache_size = cache_size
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
            if len(self._cache) >= self.cache_size:
                del self._cache[next(iter(self._cache))]
            self._cache[key] = found
        return found


def closest_points(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """The point of each segment ``a[i] -> b[i]`` nearest to point ``p``."""
    e = b - a
    ee = np.einsum("ij,ij->i", e, e)
    t = np.clip(np.einsum("ij,ij->i", p - a, e) / np.maximum(ee, 1e-300), 0.0, 1.0)
    return np.asarray(a + t[:, None] * e)


def point_segment_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distance from point ``p`` to each segment ``a[i] -> b[i]``."""
    closest = closest_points(p, a, b)
    return np.asarray(np.hypot(closest[:, 0] - p[0], closest[:, 1] - p[1]))


def segment_distance(p: FloatArray, q: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distance from the segment ``p -> q`` to each segment ``a[i] -> b[i]`` (0 where
    they cross)."""
    return np.asarray(segments_distance(p[None], q[None], a, b)[0])


def segments_distance(p: FloatArray, q: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """``(k, m)``: distance from each segment ``p[i] -> q[i]`` (``(k, 2)``) to each
    segment ``a[j] -> b[j]`` (``(m, 2)``), 0 where they cross."""
    p, q = p[:, None, :], q[:, None, :]
    d = q - p
    e = b - a

    def cross(u: FloatArray, v: FloatArray) -> FloatArray:
        return np.asarray(u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0])

    def to_segment(point: FloatArray, start: FloatArray, edge: FloatArray) -> FloatArray:
        """Distance from ``point`` to ``start -> start + edge`` (all broadcast)."""
        ee = np.maximum(edge[..., 0] ** 2 + edge[..., 1] ** 2, 1e-300)
        rel = point - start
        t = np.clip((rel[..., 0] * edge[..., 0] + rel[..., 1] * edge[..., 1]) / ee, 0.0, 1.0)
        return np.asarray(np.hypot(rel[..., 0] - t * edge[..., 0], rel[..., 1] - t * edge[..., 1]))

    # p, q on either side of each a -> b, and a, b on either side of p -> q
    side_p, side_q = cross(e, p - a), cross(e, q - a)
    side_a, side_b = cross(d, a - p), cross(d, b - p)
    crossing = (side_p * side_q <= 0) & (side_a * side_b <= 0)
    nearest = np.minimum.reduce(
        [to_segment(p, a, e), to_segment(q, a, e), to_segment(a, p, d), to_segment(b, p, d)]
    )
    return np.asarray(np.where(crossing, 0.0, nearest))


def outline_distance(corners: FloatArray, a: FloatArray, b: FloatArray) -> float:
    """Distance from the closed outline through ``corners`` (``(k, 2)``) to the
    nearest segment ``a[j] -> b[j]`` (0 if one crosses it; ``inf`` if there are none)."""
    if len(a) == 0:
        return math.inf
    return float(segments_distance(corners, np.roll(corners, -1, axis=0), a, b).min())


class Rays:
    """Rays in the layout :func:`cast` works on: one row ``[ox, oy, dx, dy,
    cross(d, o), 1]`` per ray (``rows``, ``(R, 6)``), and ``tmax`` (with its bit
    patterns, ``limit``, for the caster's last test)."""

    __slots__ = ("limit", "rows", "tmax")

    def __init__(self, rows: FloatArray, tmax: FloatArray) -> None:
        self.rows = rows
        self.tmax = tmax
        self.limit: NDArray[np.uint64] = tmax.view(np.uint64)

    @classmethod
    def of(cls, origins: FloatArray, dirs: FloatArray, tmax: FloatArray) -> Rays:
        rows = np.empty((len(origins), 6))
        rows[:, 0:2] = origins
        rows[:, 2:4] = dirs
        rows[:, 4] = dirs[:, 0] * origins[:, 1] - dirs[:, 1] * origins[:, 0]
        rows[:, 5] = 1.0
        return cls(rows, np.ascontiguousarray(tmax, dtype=np.float64))

    def __len__(self) -> int:
        return len(self.tmax)

    def subset(self, index: IntArray) -> Rays:
        return Rays(self.rows[index], self.tmax[index])


def cast(rays: Rays, cand: Candidates) -> tuple[FloatArray, IntArray]:
    """Nearest crossing of each ray with the candidate segments.

    Returns ``(t, hit)``: ``t[r]`` is the ray parameter of the nearest crossing
    (``inf`` when none within ``tmax[r]``) and ``hit[r]`` the world index of the
    crossed segment (meaningless where ``t`` is ``inf``).
    """
    t, hit, _ = _cast(rays, cand, False)
    return t, hit


def cast_distance(rays: Rays, cand: Candidates) -> FloatArray:
    """The ``t`` of :func:`cast` alone (no argmin and gather: cheaper for the
    sensors that need no hit segment)."""
    if len(cand.index) == 0:
        return np.full(len(rays.tmax), np.inf)
    best: FloatArray = _penalised(rays, cand)[0].view(np.uint64).min(axis=1).view(np.float64)
    best[best.view(np.uint64) > rays.limit] = np.inf
    return best


def _penalised(rays: Rays, cand: Candidates) -> tuple[FloatArray, FloatArray]:
    """The ``(R, m)`` ray parameters of every ray-segment pair, a crossing outside
    its segment penalised (see :func:`_cast`), and the denominators ``cross(d, e)``."""
    denom, t, side, flag = np.matmul(rays.rows, cand.block)  # four (R, m) blocks
    t /= denom
    side *= flag  # < 0: a and b strictly on the same side of the ray's line
    np.less(side, 0.0, out=flag, casting="unsafe")  # 1.0 where outside the segment
    flag *= _PENALTY
    t += flag  # also turns -0.0 into 0.0 (a crossing at the origin)
    return t, denom


def _cast(rays: Rays, cand: Candidates, denoms: bool) -> tuple[FloatArray, IntArray, FloatArray]:
    """:func:`cast`, and with ``denoms`` also ``cross(d, e)`` of each ray with the
    segment it hit (else an empty array).

    One matrix product gives the four cross products of every ray-segment pair
    (see :class:`Candidates`).  The hot path avoids masked assignment and
    ``np.where`` (both slow on large boolean masks): a crossing outside its segment
    is pushed out of the minimum by adding a huge penalty, and a crossing behind
    the ray (``t < 0``) by taking the minimum over the bit patterns of ``t`` read as
    unsigned integers: non-negative doubles order like their bit patterns, and every
    negative one (sign bit set) reads larger than any of them.  An exactly parallel
    pair has a tiny denominator, so its parameter is huge and never wins.
    """
    count = len(rays.tmax)
    if len(cand.index) == 0:
        return np.full(count, np.inf), np.zeros(count, dtype=np.intp), np.ones(count)
    t, denom = _penalised(rays, cand)
    hit = t.view(np.uint64).argmin(axis=1)
    at = hit + _row_starts(count, len(cand.index))  # where each hit is in t and denom
    best = t.take(at)
    best[best.view(np.uint64) > rays.limit] = np.inf  # behind, penalised or too far
    return best, cand.index.take(hit), denom.take(at) if denoms else _EMPTY


@functools.lru_cache(maxsize=256)
def _row_starts(rows: int, columns: int) -> IntArray:
    """Where each row of a ``(rows, columns)`` array starts in the flattened array."""
    return np.arange(rows) * columns


_EMPTY = np.zeros(0)


def cast_banded(
    rays: Rays, near: Candidates, far: Candidates, settled: float
) -> tuple[FloatArray, IntArray, FloatArray]:
    """:func:`cast` in two passes: every ray against the ``near`` segments, then only
    the rays that found nothing closer than ``settled`` against the ``far`` ones.
    Also returns ``cross(d, e)`` of each ray with the segment it hit (for the
    incidence: ``|cos| = |cross(d, e)| / |e|`` for a unit ``d``).

    Correct when every segment missing from ``near`` is farther than ``settled``
    from every ray origin (the caller picks ``settled`` so): a crossing found at
    ``t <= settled`` cannot be beaten by such a segment.  When ``far`` is small
    one pass against it is cheaper, and that is what happens.
    """
    if len(far) <= _ONE_PASS:
        return _cast(rays, far, True)
    t, hit, denom = _cast(rays, near, True)
    open_rays = np.flatnonzero(t > settled)
    if len(open_rays):
        t2, hit2, denom2 = _cast(rays.subset(open_rays), far, True)
        t[open_rays] = t2
        hit[open_rays] = hit2
        denom[open_rays] = denom2
    return t, hit, denom


def pose_matrix(x: float, y: float, heading: float) -> FloatArray:
    """The ``(6, 6)`` matrix that places robot-frame rays at pose ``(x, y, heading)``:
    a ray row ``[ox, oy, dx, dy, cross(d, o), 1]`` (see :class:`Rays`) in the robot
    frame, times this, is the same ray's row in the world (turned by the heading,
    moved to ``(x, y)``; ``cross(d, o)`` follows, being linear in ``o`` for a given
    ``d``).  The one pose transform of every cast."""
    return pose_matrices_of(np.array(pose_features(x, y, heading)), _POSE_TAKE).reshape(6, 6)


def pose_matrices(poses: FloatArray) -> FloatArray:
    """:func:`pose_matrix` of each pose ``(K, 3)``, as ``(K, 6, 6)``."""
    features = np.empty((len(poses), POSE_FEATURES))
    features[:, 6:] = 0.0, 1.0
    pose_features_of(poses, features)
    return pose_matrices_of(features, _pose_takes(len(poses))).reshape(-1, 6, 6)


@functools.lru_cache(maxsize=64)
def _pose_takes(count: int) -> IntArray:
    """The gather of :func:`pose_matrices_of` for ``count`` poses' features."""
    return _POSE_TAKE + POSE_FEATURES * np.arange(count)[:, None]


POSE_FEATURES = 8
"""How many numbers a pose matrix is made of (see :func:`_pose_layout`)."""


def pose_features(x: float, y: float, heading: float) -> list[float]:
    """What :func:`pose_matrix` is made of: ``[cos, -sin, x, y, Re z, Im z, 0, 1]``
    with ``z = (x + i y) e^(-i heading)``."""
    e = complex(math.cos(heading), -math.sin(heading))
    z = complex(x, y) * e
    return [e.real, e.imag, x, y, z.real, z.imag, 0.0, 1.0]


def pose_features_of(poses: FloatArray, out: FloatArray) -> FloatArray:
    """:func:`pose_features` of each pose ``(K, 3)``, into ``out`` (``(K, 8)``, whose
    last two columns the caller has set to 0 and 1 once)."""
    features = out.view(np.complex128)  # (K, 4): e, x + i y, z, 0 + 1i
    e, p, z = features[:, 0], features[:, 1], features[:, 2]
    np.exp(-1j * poses[:, 2], out=e)
    out[:, 2:4] = poses[:, :2]  # p
    np.multiply(p, e, out=z)
    return out


def pose_matrices_of(
    features: FloatArray, take: IntArray, out: FloatArray | None = None
) -> FloatArray:
    """The pose matrices, flattened, whose entries are ``features.flat[take]`` (each
    index in ``take`` is a feature's position in the flattened ``features``, plus
    :func:`_pose_layout`'s table for its entry), signed.  Each entry is one signed
    feature (``+ 0.0``: no ``-0.0``, as in a matrix product's sum), so this is
    exactly the matrix product of the features with a table of signs.  Written into
    ``out`` (shaped as ``take``) if given."""
    matrices = features.take(take, out=out, mode="clip")  # (no buffering: in range)
    matrices *= _POSE_SIGN
    matrices += 0.0
    return matrices


def _pose_layout() -> tuple[IntArray, FloatArray]:
    """The pose matrix as a table of the pose's features ``[cos, -sin, x, y, Re z, Im
    z, 0, 1]`` with ``z = (x + i y) e^(-i heading)``: entry ``k`` of the flattened
    matrix is feature ``table[k]`` times ``signs[k]``."""
    table, signs = np.full((6, 6), 6, dtype=np.intp), np.ones((6, 6))
    cos, minus_sin, x, y, re_z, im_z, _, one = range(8)
    # rows: ox, oy, dx, dy, cross(d, o), 1 in the robot frame; columns: in the world
    for row, col, feature, sign in [
        (0, 0, cos, 1), (0, 1, minus_sin, -1), (1, 0, minus_sin, 1), (1, 1, cos, 1),
        (5, 0, x, 1), (5, 1, y, 1),  # o' = (x, y) + R o
        (2, 2, cos, 1), (2, 3, minus_sin, -1), (3, 2, minus_sin, 1), (3, 3, cos, 1),  # d' = R d
        # cross(d', o') = cross(d, o) + cross(R d, (x, y))
        (2, 4, im_z, 1), (3, 4, re_z, -1),
        (4, 4, one, 1), (5, 5, one, 1),
    ]:  # fmt: skip
        table[row, col], signs[row, col] = feature, sign
    return table.reshape(36), signs.reshape(36)


_POSE_TAKE, _POSE_SIGN = _pose_layout()


def pose_take() -> IntArray:
    """Which of :func:`pose_features` each entry of the flattened pose matrix is."""
    return _POSE_TAKE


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
    denom, num_t, num_u, _ = np.matmul(
        Rays.of(corners, edges, np.ones(len(corners))).rows, cand.block
    )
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
