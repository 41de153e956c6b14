"""The sonar ring against an independent plain-Python ray caster, and the specular
rule at known angles."""

from __future__ import annotations

import math
import random
from pathlib import Path

import numpy as np
import pytest

from commanding_sensors import sonar_angles
from commanding_sensors.description import load_description
from commanding_sensors.sim import SimConfig, SimulatedRobot, SonarConfig, World, WorldError
from commanding_sensors.sim.geometry import FloatArray, Rays, pose_matrices, pose_matrix
from commanding_sensors.testing import building

WORLDS = Path(__file__).resolve().parent.parent / "examples" / "worlds"


PLAIN = SonarConfig(rays_per_cone=1, noise=0.0, specular=False, min_range=0.0, max_range=100.0)
RING_RADIUS = 0.25  # m: the LABMATE's sonars sit on a ring this far from its centre


def reference_range(world: World, ox: float, oy: float, angle: float) -> float:
    """Nearest crossing of one ray with every wall, one segment at a time."""
    dx, dy = math.cos(angle), math.sin(angle)
    best = math.inf
    for (ax, ay), (bx, by) in zip(
        world.segments.a.tolist(), world.segments.b.tolist(), strict=True
    ):
        ex, ey = bx - ax, by - ay
        denom = dx * ey - dy * ex
        if abs(denom) < 1e-12:
            continue
        t = ((ax - ox) * ey - (ay - oy) * ex) / denom
        u = ((ax - ox) * dy - (ay - oy) * dx) / denom
        if t >= 0 and 0 <= u <= 1:
            best = min(best, t)
    return best


def random_poses(
    world: World, robot: SimulatedRobot, count: int, seed: int
) -> list[tuple[float, float, float]]:
    rng = random.Random(seed)
    xs, ys = world.segments.a[:, 0], world.segments.a[:, 1]
    poses: list[tuple[float, float, float]] = []
    while len(poses) < count:
        pose = (
            rng.uniform(xs.min(), xs.max()),
            rng.uniform(ys.min(), ys.max()),
            rng.uniform(-4, 4),
        )
        try:
            robot.place(*pose)
        except WorldError:
            continue
        poses.append(pose)
    return poses


@pytest.mark.parametrize(
    "world",
    [
        World.from_toml(WORLDS / "hallway.toml"),
        World.from_toml(WORLDS / "two_doors.toml"),
        building(9, 7),
    ],
    ids=["hallway", "two_doors", "building-500"],
)
def test_single_ray_sonar_matches_plain_caster(world: World) -> None:
    robot = SimulatedRobot(world, config=SimConfig(sonar=PLAIN))
    bearings = sonar_angles()
    for x, y, heading in random_poses(world, robot, 40, seed=3):
        poses = np.tile([x, y, heading], (24, 1))
        got = robot.sensors.sonar_ranges(poses, None)
        for k, bearing in enumerate(bearings):
            ox = x + RING_RADIUS * math.cos(heading + bearing)
            oy = y + RING_RADIUS * math.sin(heading + bearing)
            want = reference_range(world, ox, oy, heading + bearing)
            assert got[k] == pytest.approx(want, rel=1e-9, abs=1e-9), (x, y, heading, k)


ONE_WALL = World.from_dict(
    {"start": {"x": 0.0, "y": 0.0}, "walls": [{"points": [[3.0, -20.0], [3.0, 20.0]]}]}
)


@pytest.mark.parametrize("incidence_deg", [0.0, 20.0, 39.0, 41.0, 60.0])
def test_specular_rule_at_known_angles(incidence_deg: float) -> None:
    sonar = PLAIN.model_copy(update={"specular": True, "critical_angle_deg": 40.0})
    robot = SimulatedRobot(ONE_WALL, config=SimConfig(sonar=sonar))
    heading = math.radians(incidence_deg - 7.5)  # sonar 0 looks 7.5 degrees left of heading
    ranges = robot.sensors.sonar_ranges(np.tile([0.0, 0.0, heading], (24, 1)), None)
    beam = heading + math.radians(7.5)
    expected = (3.0 - RING_RADIUS * math.cos(beam)) / math.cos(beam)
    if incidence_deg < 40.0:
        assert ranges[0] == pytest.approx(expected)
    else:
        assert ranges[0] == math.inf


def test_cone_sees_the_nearest_echo_and_limits_apply() -> None:
    sonar = PLAIN.model_copy(update={"rays_per_cone": 5, "half_width_deg": 15.0, "max_range": 5.0})
    robot = SimulatedRobot(ONE_WALL, config=SimConfig(sonar=sonar))
    ranges = robot.sensors.sonar_ranges(np.tile([0.0, 0.0, 0.0], (24, 1)), None)
    # Sonar 0 at +7.5 deg: its rays at -7.5, 0, 7.5, 15, 22.5 deg; the one at 0 deg
    # meets the wall square on and is the nearest echo.
    o = 0.25 * math.cos(math.radians(7.5))
    assert ranges[0] == pytest.approx(3.0 - o)
    assert ranges[12] == math.inf  # facing away: beyond max range / no wall


def test_noise_is_about_one_percent() -> None:
    sonar = PLAIN.model_copy(update={"noise": 0.01})
    robot = SimulatedRobot(ONE_WALL, config=SimConfig(sonar=sonar))
    poses = np.tile([0.0, 0.0, math.radians(-7.5)], (24, 1))
    clean = robot.sensors.sonar_ranges(poses, None)[0]
    rng = np.random.default_rng(5)
    samples = np.array([robot.sensors.sonar_ranges(poses, rng)[0] for _ in range(2000)])
    assert abs(samples.mean() / clean - 1) < 0.002
    assert samples.std() / clean == pytest.approx(0.01, rel=0.1)


def test_infrared_and_bumpers_near_a_wall() -> None:
    robot = SimulatedRobot(ONE_WALL)
    front = 3.0 - robot.description.outline()[0][0]
    robot.place(front - 0.3, 0.0, 0.0)  # 0.3 m from the wall
    ir = robot.sensors.infrared_ranges(*robot.true_pose, None)
    assert ir[0] == pytest.approx(0.3)
    assert all(r == math.inf for r in ir[2:7])
    assert not robot.sensors.bumpers(*robot.true_pose).any()
    robot.place(front - 0.01, 0.0, 0.0)
    pressed = robot.sensors.bumpers(*robot.true_pose).tolist()
    assert pressed == [True, False, False, False, False, False, False, True]


def test_each_sonar_is_placed_at_the_pose_it_fired_from() -> None:
    """A moving ring: every sonar at its own pose, against the plain caster."""
    world = World.from_toml(WORLDS / "two_doors.toml")
    robot = SimulatedRobot(world, config=SimConfig(sonar=PLAIN))
    bearings = sonar_angles()
    rng = np.random.default_rng(11)
    for x, y, heading in random_poses(world, robot, 20, seed=5):
        poses = np.tile([x, y, heading], (24, 1)) + rng.uniform(-0.05, 0.05, (24, 3))
        got = robot.sensors.sonar_ranges(poses, None)
        for k, bearing in enumerate(bearings):
            px, py, ph = poses[k]
            ox = px + RING_RADIUS * math.cos(ph + bearing)
            oy = py + RING_RADIUS * math.sin(ph + bearing)
            want = reference_range(world, ox, oy, ph + bearing)
            assert got[k] == pytest.approx(want, rel=1e-9, abs=1e-9), (x, y, heading, k)


@pytest.mark.parametrize(
    "world",
    [World.from_toml(WORLDS / "hallway.toml"), building(9, 7)],
    ids=["hallway", "building-500"],
)
def test_infrared_matches_plain_caster_and_fused_with_the_ring_reads_the_same(
    world: World,
) -> None:
    robot = SimulatedRobot(world)
    sensors = robot.sensors
    rng = np.random.default_rng(2)
    for x, y, heading in random_poses(world, robot, 40, seed=9):
        distances = sensors.infrared_distances(x, y, heading)
        for i, infrared in enumerate(robot.description.infrared):
            bearing = infrared.bearing
            c, s = math.cos(heading), math.sin(heading)
            ox = x + c * infrared.x - s * infrared.y
            oy = y + s * infrared.x + c * infrared.y
            want = reference_range(world, ox, oy, heading + bearing)
            want = want if want <= infrared.max_range * 1.05 else math.inf
            assert distances[i] == pytest.approx(want, rel=1e-9, abs=1e-9)
        # the ring at poses near this one, with the infrared in the same cast
        poses = np.tile([x, y, heading], (24, 1)) + rng.uniform(-0.2, 0.2, (24, 3))
        seed = int(rng.integers(1 << 30))
        fused_ring, fused = sensors.ring_and_infrared(poses, (x, y, heading), _rng(seed))
        alone_ring = sensors.sonar_ranges(poses, _rng(seed))
        assert fused_ring.tolist() == alone_ring.tolist()
        assert fused.tolist() == distances.tolist()


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def test_the_pose_matrix_places_rays_as_plain_trigonometry_does() -> None:
    rng = np.random.default_rng(4)
    origins, dirs = rng.uniform(-1, 1, (7, 2)), rng.uniform(-1, 1, (7, 2))
    local = Rays.of(origins, dirs, np.ones(7)).rows
    poses = np.column_stack([rng.uniform(-50, 50, (30, 2)), rng.uniform(-7, 7, 30)])
    for (x, y, heading), batched in zip(poses, pose_matrices(poses), strict=True):
        c, s = math.cos(heading), math.sin(heading)
        world_o = np.array([[x + c * ox - s * oy, y + s * ox + c * oy] for ox, oy in origins])
        world_d = np.array([[c * dx - s * dy, s * dx + c * dy] for dx, dy in dirs])
        want = Rays.of(world_o, world_d, np.ones(7)).rows
        assert np.allclose(local @ pose_matrix(x, y, heading), want, rtol=0, atol=1e-12)
        assert np.allclose(local @ batched, want, rtol=0, atol=1e-12)


def _poses_with_edge_cases(rng: np.random.Generator, count: int) -> FloatArray:
    """Random poses, and some with whole coordinates, heading 0, a right angle, -0.0."""
    poses = np.column_stack([rng.uniform(-50, 50, (count, 2)), rng.uniform(-7, 7, count)])
    poses[: count // 8] = np.round(poses[: count // 8])
    poses[count // 8 : count // 4, 2] = 0.0
    poses[count // 4 : count // 4 + 5, 2] = math.pi / 2
    poses[-3:] = -0.0
    return poses


def test_the_pose_matrix_is_exactly_its_features_times_a_table_of_signs() -> None:
    """The gather that builds pose matrices gives, bit for bit, the matrix product of
    the features ``[cos, -sin, x, y, Re z, Im z]`` with the table that places each
    one (with its sign), plus the constant ones: the formulation it replaced."""
    select, ones = np.zeros((6, 6, 6)), np.zeros((6, 6))
    for feature, row, col, sign in [
        (0, 0, 0, 1), (1, 0, 1, -1), (1, 1, 0, 1), (0, 1, 1, 1), (2, 5, 0, 1), (3, 5, 1, 1),
        (0, 2, 2, 1), (1, 2, 3, -1), (1, 3, 2, 1), (0, 3, 3, 1), (5, 2, 4, 1), (4, 3, 4, -1),
    ]:  # fmt: skip
        select[feature, row, col] = sign
    ones[4, 4] = ones[5, 5] = 1.0
    poses = _poses_with_edge_cases(np.random.default_rng(6), 400)
    batched = pose_matrices(poses)
    for (x, y, heading), matrix in zip(poses, batched, strict=True):
        e = complex(math.cos(heading), -math.sin(heading))
        z = complex(x, y) * e
        features = np.array([e.real, e.imag, x, y, z.real, z.imag])
        want = (features @ select.reshape(6, 36) + ones.reshape(36)).reshape(6, 6)
        assert pose_matrix(x, y, heading).tobytes() == want.tobytes()
        assert matrix.tobytes() == want.tobytes()


@pytest.mark.parametrize("model", ["labmate", "p3dx"])
def test_the_ring_and_the_infrared_placed_together_are_the_rays_placed_apart(
    model: str,
) -> None:
    """One stacked product places the ring (each sonar at its own pose) and the
    infrared (at the reading's pose): bit for bit what placing them apart gives."""
    robot = SimulatedRobot(building(3, 2), description=load_description(model))
    sensors = robot.sensors
    together = sensors._ring_and_ir
    if together is None:  # a robot without infrared: nothing to place together
        assert not sensors.infrared_count
        return
    rng = np.random.default_rng(7)
    for pose in _poses_with_edge_cases(rng, 64):
        poses = pose + rng.uniform(-0.2, 0.2, (sensors.sonar_count, 3))
        if pose[2] == 0.0:
            poses[:] = pose  # a robot at rest: every sonar fires from one pose
        x, y, heading = pose.tolist()
        got = together.at_poses(poses, (x, y, heading))
        ring = sensors._sonar_rays.at_poses(poses).rows
        infrared = sensors._ir_rays.at_pose(x, y, heading).rows
        assert got.rows.tobytes() == np.concatenate([ring, infrared]).tobytes()
        assert got.tmax.tolist() == sensors._ring_and_ir_tmax.tolist()
